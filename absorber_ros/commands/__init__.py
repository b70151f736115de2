"""Further `absorber` subcommands: each module here with `register(subparsers)` adds one (paths.py is a helper)."""
