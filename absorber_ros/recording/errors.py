"""One error tree for recordings: every message says what is wrong, where, and what to do."""

from __future__ import annotations

from ..errors import AbsorberError


class McapError(AbsorberError):
    """Base of all recording errors (reading or writing an MCAP file)."""


class NotMcapError(McapError):
    """The file is not MCAP at all (bad magic)."""

    def __init__(self, path: str, found: bytes) -> None:
        self.path = path
        super().__init__(
            f"{path}: not an MCAP file (starts with {found[:8]!r}, expected b'\\x89MCAP0\\r\\n'); "
            "pass a recording written by `absorber run` or `absorber record`")


class TruncatedMcapError(McapError):
    """The file ends before its summary (recorder killed, disk full, copy interrupted)."""

    def __init__(self, path: str, offset: int, detail: str) -> None:
        self.path = path
        self.offset = offset
        super().__init__(
            f"{path}: truncated or damaged at byte {offset} ({detail}); completed chunks before it are readable: "
            f"`absorber analyze {path} --recover FIXED.mcap` writes them into a complete file")


class CorruptMcapError(McapError):
    """A record inside the file is damaged (CRC mismatch, bad length, bad compression)."""

    def __init__(self, path: str, offset: int, detail: str) -> None:
        self.path = path
        self.offset = offset
        super().__init__(f"{path}: corrupt record at byte {offset} ({detail}); "
                         f"try `absorber analyze {path} --recover FIXED.mcap` to keep the intact chunks")


class ForeignMcapError(McapError):
    """A valid MCAP that was not written by absorber_ros (or lacks what the analysis needs)."""

    def __init__(self, path: str, detail: str) -> None:
        self.path = path
        super().__init__(f"{path}: {detail}; `absorber analyze` needs a recording of `absorber run`/`absorber record`"
                         " (metadata record `absorber_run` and the /absorber topics)")


class DecodeError(McapError):
    """A message payload does not match its recorded schema (short, garbage or another type)."""

    def __init__(self, topic: str, msgtype: str, size: int, cause: BaseException, what: str = "message") -> None:
        self.topic = topic
        if what == "schema":
            text = f"the {size}-byte schema {msgtype} of {topic} cannot be decoded ({type(cause).__name__}: {cause})"
        else:
            text = (f"a {size}-byte message on {topic} does not match the schema {msgtype} "
                    f"({type(cause).__name__}: {cause})")
        super().__init__(text)


class UnknownTypeError(McapError, KeyError):
    """A message type with no known Jazzy definition."""

    def __init__(self, msgtype: str, known: list[str]) -> None:
        self.msgtype = msgtype
        super().__init__(f"no ROS 2 Jazzy definition for message type `{msgtype}`; known: {', '.join(known)} "
                         "(install rosbags for the full Jazzy type store)")

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0])


class WriterStateError(McapError):
    """The writer lifecycle was not followed (start -> add_topic -> write -> finish)."""
