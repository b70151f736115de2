"""Output paths checked before anything runs or is written: the right kind, and writable.

`check_output_dir(path, flag)` and `check_output_file(path, flag)` raise `OutputPathError` (exit 2
from the CLI) naming the flag, the path and what is wrong. Neither creates anything the caller would
not: a missing folder is only checked to be creatable (its nearest existing ancestor is a writable
folder). Writability is probed by creating and removing a uniquely named file, since `os.access` says
yes to root even on a read-only mount.
"""

from __future__ import annotations

import errno
import os
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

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


FIRST_WRITE_BYTES = 128 * 1024
"""Free space an output needs before a command starts writing: what `absorber run` writes before its impact (the
parameter files, the metadata, the logs) and the recorder's first two 64 KiB chunks. A default run takes about
280 kB in all (measured: 277 945 bytes, 317 steps); a disk that fills later ends the run cleanly (exit 1)."""


def check_free_space(path: Path | str, flag: str, need: int = FIRST_WRITE_BYTES) -> None:
    """The disk of `path` (or of its nearest existing folder) has `need` bytes free for this user, else
    `OutputPathError` naming the flag, the free and the needed bytes."""
    p = Path(path).expanduser().absolute()
    anc = next((a for a in (p, *p.parents) if a.exists()), None)
    if anc is None:
        return
    try:
        st = os.statvfs(anc)
    except OSError:
        return
    free = st.f_bavail * st.f_frsize
    if free < need:
        raise OutputPathError(flag, path, f"its disk has {free} bytes free; a run needs at least {need} to start "
                              "(make room, or give a folder on another disk)")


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


# ----------------------------------------------------------------------------- atomic outputs
PARTIAL = ".absorber-partial-"
"""Prefix of a command's staging folder (``.absorber-partial-<pid>``) inside an output folder that exists."""


def commit_dir(staging: Path, out: Path) -> None:
    """Put the folder `staging` in place of `out` as a whole (the old `out`, if any, goes only once the new one is
    in): `absorber run`'s commit of a run folder, and `StagedOutputs`' when `out` did not exist."""
    old = None
    if out.exists():
        old = out.with_name(f".{out.name}.old-{os.getpid()}")
        out.rename(old)
    staging.rename(out)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class StagedOutputs:
    """A command's output files written into a staging folder and put in place only once all are written (issue 27,
    principle 9): a command killed, interrupted or out of disk space mid-write leaves `out` as it was.

    `out` missing: the staging folder is a sibling, renamed to `out` as a whole (`commit_dir`, as `absorber run`
    does). `out` existing (it may hold other files: a sweep's results, the user's): the staging folder is
    ``out/.absorber-partial-<pid>``; at the end the staged files replace their namesakes one rename each, the
    command's files of an earlier call (`owned`) that this call did not write are removed, and the files in `last`
    (the report, the summary: they name the rest) go last. Staging folders of dead processes are removed.

        with StagedOutputs(out, owned=lambda n: n.endswith(".png")) as st:
            write_figures(..., st.dir)
        st.final(path_in_staging)  # where a written file ended up
    """

    def __init__(self, out: Path | str, owned: Callable[[str], bool], last: tuple[str, ...] = ()) -> None:
        self.out = Path(out)
        self.owned = owned
        self.last = last
        self.whole = not self.out.exists()
        if self.whole:
            self.dir = self.out.with_name(f".{self.out.name}{PARTIAL}{os.getpid()}")
        else:
            self.dir = self.out / f"{PARTIAL}{os.getpid()}"
            for old in self.out.glob(f"{PARTIAL}*"):
                pid = old.name[len(PARTIAL):]
                if pid.isdigit() and not _alive(int(pid)):
                    shutil.rmtree(old, ignore_errors=True)

    def __enter__(self) -> StagedOutputs:
        self.out.parent.mkdir(parents=True, exist_ok=True)
        shutil.rmtree(self.dir, ignore_errors=True)
        self.dir.mkdir()
        return self

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None, tb: Any) -> None:
        if kind is not None:
            shutil.rmtree(self.dir, ignore_errors=True)
            return
        try:
            self._publish()
        except BaseException:
            shutil.rmtree(self.dir, ignore_errors=True)
            raise

    def final(self, p: Path | str) -> Path:
        """Where the staged file `p` is once published."""
        return self.out / Path(p).relative_to(self.dir)

    def _publish(self) -> None:
        if self.whole:
            commit_dir(self.dir, self.out)
            return
        staged = sorted(p.name for p in self.dir.iterdir())
        for n in staged:  # what would stop a rename half-way, found before anything moves
            if (self.out / n).is_dir():
                raise IsADirectoryError(errno.EISDIR, os.strerror(errno.EISDIR), str(self.dir / n), None,
                                        str(self.out / n))
        first = [n for n in staged if n not in self.last]
        for n in first:
            os.replace(self.dir / n, self.out / n)
        for p in self.out.iterdir():
            if p.name not in staged and p.is_file() and self.owned(p.name):
                p.unlink()
        for n in self.last:
            if n in staged:
                os.replace(self.dir / n, self.out / n)
        self.dir.rmdir()
