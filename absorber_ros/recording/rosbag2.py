"""What rosbag2 (Jazzy, ``rosbag2_storage_mcap``) puts around the messages: QoS YAML and bag metadata.

Jazzy writes bag format version 9: QoS policies as lower-case names, durations as sec/nsec with
"infinite" = (9223372036, 854775807).
"""

from __future__ import annotations

from typing import Any

import yaml

from ..topics import QosSpec

BAG_VERSION = 9
INFINITE = {"sec": 9223372036, "nsec": 854775807}


def qos_profile(q: QosSpec) -> dict[str, Any]:
    """One offered QoS profile as rosbag2 v9 serializes it."""
    return {
        "history": q.history,
        "depth": q.depth,
        "reliability": q.reliability,
        "durability": q.durability,
        "deadline": dict(INFINITE),
        "lifespan": dict(INFINITE),
        "liveliness": "automatic",
        "liveliness_lease_duration": dict(INFINITE),
        "avoid_ros_namespace_conventions": False,
    }


def offered_qos_yaml(q: QosSpec) -> str:
    """The channel metadata value ``offered_qos_profiles`` (a YAML list with one profile)."""
    return yaml.safe_dump([qos_profile(q)], default_flow_style=False, sort_keys=False).strip()


def bag_metadata_yaml(topics: list[dict[str, Any]], start_ns: int, end_ns: int, file_name: str) -> str:
    """The ``serialized_metadata`` of the ``rosbag2`` metadata record (BagMetadata, version 9).

    `topics`: dicts with name, type, qos (QosSpec), rihs01, count.
    """
    count = sum(int(t["count"]) for t in topics)
    duration = max(0, end_ns - start_ns) if count else 0
    start = start_ns if count else 0
    info = {
        "version": BAG_VERSION,
        "storage_identifier": "mcap",
        "duration": {"nanoseconds": duration},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": count,
        "topics_with_message_count": [
            {
                "topic_metadata": {
                    "name": t["name"],
                    "type": t["type"],
                    "serialization_format": "cdr",
                    "offered_qos_profiles": [qos_profile(t["qos"])],
                    "type_description_hash": t["rihs01"],
                },
                "message_count": int(t["count"]),
            }
            for t in topics
        ],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [file_name],
        "files": [{"path": file_name, "starting_time": {"nanoseconds_since_epoch": start},
                   "duration": {"nanoseconds": duration}, "message_count": count}],
        "custom_data": {},
        "ros_distro": "jazzy",
    }
    return yaml.safe_dump(info, default_flow_style=False, sort_keys=False)
