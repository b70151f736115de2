"""Exception tree of the core: every user-facing error names what is wrong and what is allowed."""

from __future__ import annotations

import errno

STORAGE_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EFBIG, errno.EROFS, errno.EIO})
"""Errors of the disk under a command's files (full, over quota or a size limit, read-only, failing): the user's to
fix, so every command and process ends with a message naming the file, not a traceback."""


class AbsorberError(Exception):
    """Base of all errors raised by absorber_ros."""


class ScenarioError(AbsorberError, ValueError):
    """A scenario file or override is invalid: names the key, the value and the allowed range."""

    def __init__(self, key: str, message: str) -> None:
        self.key = key
        self.message = message
        super().__init__(f"`{key}`: {message}" if key else message)


class CommandError(AbsorberError, ValueError):
    """A valve command is malformed (wrong length, non-finite samples)."""
