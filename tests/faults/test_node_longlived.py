"""Issue 27: long-lived nodes — reset served at once, a start that cannot happen reported and retried."""

from __future__ import annotations

import json
import time

import pytest
from support import running_plant, start, summary, wait_for

from absorber_ros.ros.graph import next_domain_id

pytestmark = pytest.mark.ros


def test_reset_mid_run_is_served_at_once_even_without_slack(tmp_path):
    """Realtime at a period (0.5 ms) shorter than an executor round plus margin: `has_slack` never holds,
    so `reset` used to wait for the end of the stroke and the finished run was labelled aborted. Now the
    loop's wait set wakes on the request: it is served at once, long before the impact at 1 s
    of simulated time (5 s of wall time here), and the run is written as aborted by the reset. The answer
    comes once the run is written and the rig set up again (measured 2.6 s on a loaded 2-core machine,
    most of it letting the subscribers acknowledge the tail); the run itself stops at the request."""
    from std_srvs.srv import Trigger

    from absorber_ros.ros.graph import Probe

    dom = next_domain_id()
    out = tmp_path / "run"
    p = start(dom, "run", "--timing", "realtime", "--real-time-factor", "0.2", "--set", "impact.time=1.0",
              "--out", str(out), "--no-record", "--json")
    try:
        assert wait_for(lambda: running_plant(out), 60), "the run did not start"
        with Probe(dom, "resetter") as probe:
            cli = probe.node.create_client(Trigger, "/absorber/reset")
            assert cli.wait_for_service(timeout_sec=20)
            t0 = time.monotonic()
            fut = cli.call_async(Trigger.Request())
            assert probe.spin_until(fut.done, 20)
            took = time.monotonic() - t0
        o, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    assert fut.result().success, fut.result()
    assert took < 8.0, took
    assert p.returncode == 1 and "run aborted by reset" in err, err
    s = summary(out)
    assert s["complete"] is False and s["aborted"] == "run aborted by reset", json.dumps(s)
    assert s["steps"] < 10_000, s["steps"]  # aborted before the impact step (1.0 s / 0.1 ms)
