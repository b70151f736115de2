"""`python -m absorber_ros`: the `absorber` command. A signal while its modules load ends it at once with the
documented status (128 + the signal: nothing is open yet); `cli.main` installs the command's policy
(`absorber_ros.signals`)."""

import os
import signal
import sys

for _sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
    signal.signal(_sig, lambda signum, _frame: os._exit(128 + signum))

from .cli import main  # noqa: E402 - after the handlers above

sys.exit(main())
