"""Recording runs as rosbag2-compatible MCAP (no rclpy): writer, schema store, reader, NumPy loader.

Time base: ``log_time`` = ``publish_time`` = nanoseconds of the simulated clock (t = 0 at the run start).
"""

from .definitions import TypeDefinition, definition
from .errors import CorruptMcapError, ForeignMcapError, McapError, NotMcapError, TruncatedMcapError
from .reader import Recording, TopicInfo, load, open_recording, parse_recording, topic_arrays
from .recover import recover
from .writer import RESULT_METADATA, RUN_METADATA, RecordingWriter, WriteStats, stamp_ns

__all__ = [
    "CorruptMcapError", "ForeignMcapError", "McapError", "NotMcapError", "RESULT_METADATA", "RUN_METADATA",
    "Recording", "RecordingWriter", "TopicInfo", "TruncatedMcapError", "TypeDefinition", "WriteStats",
    "definition", "load", "open_recording", "parse_recording", "recover", "stamp_ns", "topic_arrays",
]
