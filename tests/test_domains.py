"""The ROS domains the tests use: `ABSORBER_TEST_DOMAINS`, else from `ROS_DOMAIN_ID` on, else 21-140; under
pytest-xdist each worker its own slice of them; a domain a live process was started on, or one handed out less than
`REUSE_S` ago, is skipped."""

from __future__ import annotations

import pytest

pytest.importorskip("rclpy")

from absorber_ros.ros import graph  # noqa: E402

XDIST = ("PYTEST_XDIST_WORKER", "PYTEST_XDIST_WORKER_COUNT")


@pytest.fixture(autouse=True)
def not_a_worker(monkeypatch: pytest.MonkeyPatch, request: pytest.FixtureRequest) -> None:
    """Each test starts as a plain pytest run would (this file may itself run in an xdist worker), on a machine
    where no other process holds a domain (but in the test of that)."""
    for name in XDIST:
        monkeypatch.delenv(name, raising=False)
    if request.node.name != "test_a_domain_a_live_process_was_started_on_is_skipped":
        monkeypatch.setattr(graph, "busy_domains", set)
    monkeypatch.setattr(graph, "_HANDED", {})
    if request.node.name != "test_a_domain_handed_out_moments_ago_waits_out_the_lease":
        monkeypatch.setattr(graph, "REUSE_S", 0.0)


@pytest.mark.parametrize(("test_domains", "ros_domain", "expected"), [
    ("141-160", "205", (141, 160)),  # the explicit range wins
    (None, "7", (7, 126)),  # from the user's own domain on
    (None, "230", (113, 232)),  # moved down to end at the last valid domain
    (None, None, (21, 140)),
    (None, "", (21, 140)),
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
    assert [graph.next_domain_id() for _ in range(120)] == [*range(101, 220), 100]


@pytest.mark.parametrize(("count", "expected"), [
    (1, [(140, 199)]),
    (2, [(140, 169), (170, 199)]),
    (3, [(140, 159), (160, 179), (180, 199)]),
    (4, [(140, 154), (155, 169), (170, 184), (185, 199)]),
    (7, [(140, 147), (148, 155), (156, 163), (164, 171), (172, 179), (180, 187), (188, 199)]),  # the last: the rest
])
def test_each_xdist_worker_takes_its_own_slice(monkeypatch: pytest.MonkeyPatch, count: int,
                                               expected: list[tuple[int, int]]) -> None:
    """Workers gw0 ... gwN-1 split the range into consecutive slices that cover it and never overlap."""
    monkeypatch.setenv("ABSORBER_TEST_DOMAINS", "140-199")
    monkeypatch.setenv("PYTEST_XDIST_WORKER_COUNT", str(count))
    got = []
    for k in range(count):
        monkeypatch.setenv("PYTEST_XDIST_WORKER", f"gw{k}")
        got.append(graph._domain_range())
    assert got == expected
    domains = [d for lo, hi in got for d in range(lo, hi + 1)]
    assert domains == list(range(140, 200))


def test_a_worker_cycles_only_through_its_slice(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(graph, "_RANGE", [])
    monkeypatch.setattr(graph, "_NEXT", [])
    monkeypatch.delenv("ABSORBER_TEST_DOMAINS", raising=False)
    monkeypatch.setenv("ROS_DOMAIN_ID", "100")  # 100-219 for the whole run
    monkeypatch.setenv("PYTEST_XDIST_WORKER", "gw1")
    monkeypatch.setenv("PYTEST_XDIST_WORKER_COUNT", "4")
    assert [graph.next_domain_id() for _ in range(32)] == [*range(130, 160), 130, 131]


def test_a_domain_handed_out_moments_ago_waits_out_the_lease(monkeypatch: pytest.MonkeyPatch) -> None:
    """A killed participant stays in the graph for its lease (Fast DDS: 20 s), so a domain comes back only
    `REUSE_S` after it was handed out: with two domains, the third test waits for the first's to be free again."""
    import time

    monkeypatch.setattr(graph, "_RANGE", [(150, 151)])
    monkeypatch.setattr(graph, "_NEXT", [])
    monkeypatch.setattr(graph, "REUSE_S", 0.6)
    t0 = time.monotonic()
    assert [graph.next_domain_id(), graph.next_domain_id()] == [150, 151]
    assert graph.next_domain_id() == 150
    assert time.monotonic() - t0 >= 0.6
    monkeypatch.setattr(graph, "BUSY_WAIT_S", 0.0)  # no time to wait: the least recently handed out
    assert graph.next_domain_id() == 151


@pytest.mark.parametrize(("domains", "worker", "count", "match"), [
    ("140-145", "gw0", "4", "ABSORBER_TEST_DOMAINS 140-145 is 6 domains: too few for 4 xdist workers"),
    ("140-199", "gw4", "4", "PYTEST_XDIST_WORKER must be gwK with K below PYTEST_XDIST_WORKER_COUNT"),
    ("140-199", "main", "2", "PYTEST_XDIST_WORKER must be gwK"),
    ("140-199", "gw0", "", "PYTEST_XDIST_WORKER must be gwK"),
    ("40-21", "gw0", "2", "ABSORBER_TEST_DOMAINS must be 'lo-hi'"),  # the range's own check comes first
])
def test_a_split_that_cannot_work_is_refused_naming_it(monkeypatch: pytest.MonkeyPatch, domains: str, worker: str,
                                                       count: str, match: str) -> None:
    monkeypatch.setenv("ABSORBER_TEST_DOMAINS", domains)
    monkeypatch.setenv("PYTEST_XDIST_WORKER", worker)
    monkeypatch.setenv("PYTEST_XDIST_WORKER_COUNT", count)
    with pytest.raises(ValueError, match=match):
        graph._domain_range()


def test_a_domain_a_live_process_was_started_on_is_skipped(monkeypatch: pytest.MonkeyPatch) -> None:
    """A process still alive on the next domain (a node an earlier test left stopping) is seen in /proc, and that
    domain is passed over; once it has ended, the domain is used again."""
    import os
    import subprocess
    import sys

    if not os.path.isdir("/proc"):
        pytest.skip("no /proc")
    monkeypatch.setattr(graph, "_RANGE", [(221, 224)])
    monkeypatch.setattr(graph, "_NEXT", [222])
    p = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"],
                         env={**os.environ, "ROS_DOMAIN_ID": "222"})
    try:
        import time

        t_end = time.monotonic() + 10
        while 222 not in graph.busy_domains() and time.monotonic() < t_end:
            time.sleep(0.05)
        assert 222 in graph.busy_domains()
        assert graph.next_domain_id() == 223
    finally:
        p.kill()
        p.wait()
    monkeypatch.setattr(graph, "_NEXT", [222])
    assert 222 not in graph.busy_domains() and graph.next_domain_id() == 222
