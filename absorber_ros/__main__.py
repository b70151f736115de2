import sys

try:
    from .cli import main
except KeyboardInterrupt:  # Ctrl-C while the command's modules load
    sys.exit(130)

sys.exit(main())
