"""The Fast DDS profile the processes start with (`absorber_ros.ros.dds`): a reliable writer's tail is acknowledged
within a heartbeat of 50 ms, not Fast DDS's 3 s; a user's own profile or RMW is left alone."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import pytest

from absorber_ros.ros import dds
from absorber_ros.ros.graph import next_domain_id


def test_the_profile_is_set_unless_the_user_chose_one() -> None:
    env: dict[str, str] = {}
    assert dds.use_profile(env) == str(dds.PROFILE) and env[dds.PROFILE_VARS[0]] == str(dds.PROFILE)
    for var in dds.PROFILE_VARS:
        mine = {var: "/home/me/profile.xml"}
        assert dds.use_profile(mine) is None and mine == {var: "/home/me/profile.xml"}
    other = {"RMW_IMPLEMENTATION": "rmw_cyclonedds_cpp"}
    assert dds.use_profile(other) is None and dds.PROFILE_VARS[0] not in other
    assert dds.use_profile({"RMW_IMPLEMENTATION": "rmw_fastrtps_cpp"}) == str(dds.PROFILE)


def test_the_shipped_profile_names_a_50_ms_heartbeat(tmp_path) -> None:
    assert dds.heartbeat_ms() == 50.0
    bad = tmp_path / "p.xml"
    bad.write_text(dds.PROFILE.read_text().replace('is_default_profile="true"', 'is_default_profile="false"'))
    with pytest.raises(ValueError, match="no default data_writer profile"):
        dds.heartbeat_ms(bad)


READER = textwrap.dedent("""
    import sys, rclpy
    from std_msgs.msg import Int32
    rclpy.init()
    n = rclpy.create_node("dds_reader")
    n.create_subscription(Int32, "/dds_check", lambda m: None, 10)
    print("ready", flush=True)
    try:
        rclpy.spin(n)
    except BaseException:
        pass
""")
WRITER = textwrap.dedent("""
    import sys, time, rclpy
    from rclpy.duration import Duration
    from std_msgs.msg import Int32
    from absorber_ros.ros.dds import use_profile
    if sys.argv[1] == "profile":
        use_profile()
    rclpy.init()
    n = rclpy.create_node("dds_writer")
    p = n.create_publisher(Int32, "/dds_check", 10)
    t_end = time.monotonic() + 60
    while p.get_subscription_count() == 0 and time.monotonic() < t_end:
        time.sleep(0.05)
    time.sleep(0.5)
    waits = []
    for i in range(4):
        p.publish(Int32(data=i))
        t0 = time.monotonic()
        assert p.wait_for_all_acked(Duration(seconds=10))
        waits.append(time.monotonic() - t0)
        time.sleep(0.1)
    print(max(waits), flush=True)
""")


def _longest_ack_wait(mode: str) -> float:
    env = {**os.environ, "ROS_DOMAIN_ID": str(next_domain_id())}
    for var in dds.PROFILE_VARS:
        env.pop(var, None)
    reader = subprocess.Popen([sys.executable, "-c", READER], env=env, stdout=subprocess.PIPE, text=True)
    try:
        assert reader.stdout is not None and reader.stdout.readline().strip() == "ready"
        w = subprocess.run([sys.executable, "-c", WRITER, mode], env=env, capture_output=True, text=True, timeout=120)
        assert w.returncode == 0, w.stderr
        return float(w.stdout.split()[-1])
    finally:
        reader.kill()  # nothing of the reader's is checked: no need for a clean exit, which took over 10 s under load
        reader.wait(10)


@pytest.mark.timing
@pytest.mark.parametrize(("mode", "longest"), [("profile", (0.0, 1.0)), ("fast_dds_default", (0.3, 3.5))])
def test_a_writers_tail_is_acknowledged_within_a_heartbeat(mode: str, longest: tuple[float, float]) -> None:
    """Four samples, each waited for until acknowledged: with the profile every wait is well under a second; with
    Fast DDS's own 3 s heartbeat the longest of four is over 0.3 s (all four under it: chance 1e-4), which is
    what the plant's end of run waited (1.2-2 s measured)."""
    lo, hi = longest
    got = _longest_ack_wait(mode)
    assert lo <= got <= hi, got
