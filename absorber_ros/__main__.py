"""`python -m absorber_ros` and the `absorber` console script: the `absorber` command. A signal while its modules
load ends it at once with the documented status (128 + the signal: nothing is open yet); `cli.main` installs the
command's policy (`absorber_ros.signals`)."""

import os
import signal
import sys


def entry() -> int:
    """The command, with the load-time handlers in place before `cli` (and everything it imports) loads."""
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, lambda signum, _frame: os._exit(128 + signum))
    from .cli import main

    return main()


if __name__ == "__main__":
    sys.exit(entry())
