"""The ROS domains the tests use: `ABSORBER_TEST_DOMAINS`, else from `ROS_DOMAIN_ID` on, else 21-40."""

from __future__ import annotations

import pytest

pytest.importorskip("rclpy")

from absorber_ros.ros import graph  # noqa: E402


@pytest.mark.parametrize(("test_domains", "ros_domain", "expected"), [
    ("141-160", "205", (141, 160)),  # the explicit range wins
    (None, "7", (7, 26)),  # from the user's own domain on
    (None, "230", (213, 232)),  # moved down to end at the last valid domain
    (None, None, (21, 40)),
    (None, "", (21, 40)),
])
def test_domain_range_follows_the_environment(monkeypatch: pytest.MonkeyPatch, test_domains: str | None,
                                              ros_domain: str | None, expected: tuple[int, int]) -> None:
    for name, value in (("ABSORBER_TEST_DOMAINS", test_domains), ("ROS_DOMAIN_ID", ros_domain)):
        if value is None:
            monkeypatch.delenv(name, raising=False)
        else:
            monkeypatch.setenv(name, value)
    assert graph._domain_range() == expected


@pytest.mark.parametrize(("name", "value"), [("ABSORBER_TEST_DOMAINS", "40-21"), ("ABSORBER_TEST_DOMAINS", "x"),
                                             ("ROS_DOMAIN_ID", "233"), ("ROS_DOMAIN_ID", "seven")])
def test_a_bad_domain_setting_is_refused_naming_it(monkeypatch: pytest.MonkeyPatch, name: str, value: str) -> None:
    monkeypatch.delenv("ABSORBER_TEST_DOMAINS", raising=False)
    monkeypatch.setenv(name, value)
    with pytest.raises(ValueError, match=name):
        graph._domain_range()


def test_the_range_is_read_once(monkeypatch: pytest.MonkeyPatch) -> None:
    """A test that points `ROS_DOMAIN_ID` at its own domain (for its child processes) does not move the range."""
    monkeypatch.setattr(graph, "_RANGE", [])
    monkeypatch.setattr(graph, "_NEXT", [])
    monkeypatch.delenv("ABSORBER_TEST_DOMAINS", raising=False)
    monkeypatch.setenv("ROS_DOMAIN_ID", "100")
    first = graph.next_domain_id()
    monkeypatch.setenv("ROS_DOMAIN_ID", str(first))
    assert [graph.next_domain_id() for _ in range(20)] == [*range(101, 120), 100]
