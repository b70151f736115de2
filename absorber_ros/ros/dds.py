"""The Fast DDS profile every absorber_ros process starts with, unless its user named one.

Fast DDS's reliable writers send a heartbeat every 3 s; a reader acknowledges what it has only in answer to one.
So a plant waiting at the end of a run for its subscribers to acknowledge the tail (`wait_for_all_acked`, what
lets a stalled recorder catch up) waited 1.2-2 s after every run (measured: the first of its ten topics), and a
reader that lost a sample under load asked for it again up to 3 s later. The shipped profile
(`fastdds_profile.xml`) sets the heartbeat period to 50 ms: the wait is gone (µs), and a lost sample is asked
for again within 50 ms. It only names that time: rmw_fastrtps applies each topic's ROS QoS over it.
"""

from __future__ import annotations

import os
from collections.abc import MutableMapping
from pathlib import Path

PROFILE = Path(__file__).with_name("fastdds_profile.xml")
PROFILE_VARS = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")
"""Where Fast DDS looks for a profile file (the first is what the Jazzy wheels' Fast DDS 2.x reads)."""
FAST_DDS_RMWS = ("", "rmw_fastrtps_cpp", "rmw_fastrtps_dynamic_cpp")


def use_profile(environ: MutableMapping[str, str] | None = None) -> str | None:
    """Point Fast DDS at `PROFILE` in `environ` (default: this process's, before `rclpy.init`), unless the user
    set a profile file or another RMW; the file set, or None when left alone."""
    env = os.environ if environ is None else environ
    if any(env.get(v) for v in PROFILE_VARS) or env.get("RMW_IMPLEMENTATION", "") not in FAST_DDS_RMWS:
        return None
    if not PROFILE.is_file():
        return None
    env[PROFILE_VARS[0]] = str(PROFILE)
    return str(PROFILE)


def heartbeat_ms(profile: Path = PROFILE) -> float:
    """The default writer profile's heartbeat period in `profile`, ms (what the docs say is read from the file)."""
    import xml.etree.ElementTree as ET

    ns = {"f": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}
    w = ET.parse(profile).getroot().find("f:profiles/f:data_writer[@is_default_profile='true']", ns)
    hb = None if w is None else w.find("f:times/f:heartbeatPeriod", ns)
    if hb is None:
        raise ValueError(f"{profile}: no default data_writer profile with a heartbeatPeriod")
    return int(hb.findtext("f:sec", "0", ns)) * 1e3 + int(hb.findtext("f:nanosec", "0", ns)) * 1e-6
