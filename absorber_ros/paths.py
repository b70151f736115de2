"""Output paths checked before anything runs or is written: the right kind, and writable.

`check_output_dir(path, flag)` and `check_output_file(path, flag)` raise `OutputPathError` (exit 2
from the CLI) naming the flag, the path and what is wrong. Neither creates anything the caller would
not: a missing folder is only checked to be creatable (its nearest existing ancestor is a writable
folder). Writability is probed by creating and removing a uniquely named file, since `os.access` says
yes to root even on a read-only mount.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from .errors import AbsorberError


class OutputPathError(AbsorberError):
    """An output path is of the wrong kind, or its folder cannot be written."""

    def __init__(self, flag: str, path: Path | str, message: str) -> None:
        self.flag = flag
        self.path = Path(path)
        super().__init__(f"`{flag} {path}`: {message}")


def _probe_writable(folder: Path) -> str | None:
    """None if a file can be created in `folder`, else the reason."""
    try:
        fd, name = tempfile.mkstemp(prefix=".absorber_probe_", dir=folder)
    except OSError as exc:
        return exc.strerror or str(exc)
    os.close(fd)
    os.unlink(name)
    return None


def _check_creatable(path: Path, flag: str, shown: Path | str) -> None:
    """`path` does not exist: its nearest existing ancestor must be a writable folder."""
    for anc in path.parents:
        if anc.exists():
            if not anc.is_dir():
                raise OutputPathError(flag, shown, f"{anc} is a file, so no folder can be created under it")
            why = _probe_writable(anc)
            if why is not None:
                raise OutputPathError(flag, shown, f"cannot create it: {anc} is not writable ({why})")
            return
    # no ancestor exists at all: only possible for a relative path whose cwd vanished
    raise OutputPathError(flag, shown, "none of its parent folders exists")


def check_output_dir(path: Path | str, flag: str) -> Path:
    """`path` is a folder that exists and is writable, or can be created; returns it as a Path."""
    p = Path(path).expanduser()
    if p.exists():
        if not p.is_dir():
            raise OutputPathError(flag, path, "is an existing file; give a folder (it is created if missing)")
        why = _probe_writable(p)
        if why is not None:
            raise OutputPathError(flag, path, f"the folder is not writable ({why})")
        return p
    if p.is_symlink():
        raise OutputPathError(flag, path, "is a dangling symbolic link")
    _check_creatable(p.absolute(), flag, path)
    return p


def check_output_file(path: Path | str, flag: str, *, distinct_from: Path | str | None = None) -> Path:
    """`path` can be written as a file (existing files are replaced); returns it as a Path.

    With `distinct_from`, also refuses a `path` that is that input file (by name, link or inode):
    writing the output would destroy the input while it is read.
    """
    p = Path(path).expanduser()
    if p.is_dir():
        raise OutputPathError(flag, path, "is a folder; give a file name")
    if distinct_from is not None:
        src = Path(distinct_from).expanduser()
        same = p.absolute() == src.absolute() or p.resolve() == src.resolve()
        if not same and p.exists() and src.exists():
            same = os.path.samefile(p, src)
        if same:
            raise OutputPathError(flag, path, f"is the input file {distinct_from}; writing it would destroy what "
                                              "is read. Give another file name")
    if p.exists():
        if not p.is_file():
            raise OutputPathError(flag, path, "exists and is not a regular file")
        try:
            with open(p, "r+b"):
                pass
        except OSError as exc:
            raise OutputPathError(flag, path, f"the file cannot be written ({exc.strerror or exc})") from None
        parent = p.absolute().parent
        why = _probe_writable(parent)
        if why is not None:
            raise OutputPathError(flag, path, f"its folder {parent} is not writable ({why})")
        return p
    if p.is_symlink():
        raise OutputPathError(flag, path, "is a dangling symbolic link")
    parent = p.absolute().parent
    if parent.exists():
        if not parent.is_dir():
            raise OutputPathError(flag, path, f"{parent} is a file, not a folder")
        why = _probe_writable(parent)
        if why is not None:
            raise OutputPathError(flag, path, f"its folder {parent} is not writable ({why})")
        return p
    _check_creatable(parent, flag, path)
    return p


class InputPathError(AbsorberError):
    """An input path that is not a regular file (a device, a FIFO, a socket, a folder) or cannot be opened."""

    def __init__(self, what: str, path: Path | str, message: str) -> None:
        self.what = what
        self.path = Path(path)
        super().__init__(f"{what} {path}: {message}")


def _kind(mode: int) -> str:
    import stat

    for test, name in ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO (named pipe)"),
                       (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                       (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return name
    return "not a regular file"


def check_input_file(path: Path | str, what: str) -> Path:
    """`path` (symbolic links followed) is a regular file: else `InputPathError` at once, naming its kind. Reading a
    device never ends (/dev/zero), opening a FIFO blocks until a writer comes: inputs are files, not streams. `stat`
    neither opens nor blocks."""
    p = Path(path).expanduser()
    try:
        st = os.stat(p)
    except FileNotFoundError:
        raise InputPathError(what, path, "no such file" + (" (a dangling symbolic link)" if p.is_symlink() else "")
                             ) from None
    except OSError as exc:
        raise InputPathError(what, path, f"cannot be read ({exc.strerror or exc})") from None
    import stat

    if not stat.S_ISREG(st.st_mode):
        kind = _kind(st.st_mode)
        target = f" (a link to {os.path.realpath(p)})" if p.is_symlink() else ""
        raise InputPathError(what, path, f"is {kind}{target}, not a regular file; give a file")
    return p
