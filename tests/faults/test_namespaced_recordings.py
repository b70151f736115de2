"""Namespaced runs are first-class (issue 27, principle 7): a recording of `absorber run --namespace rig_a` is
analysed and replayed offline as one in /absorber is (the namespace from its ``absorber_run`` record, else from its
topics), and a file holding several rigs takes `--namespace` (refused without it, naming them)."""

from __future__ import annotations

import json

import pytest
from conftest import scenario
from faults_support import _default_run, cli, write_run
from test_recording_support import TOPIC_TYPES, cdr, step_messages

from absorber_ros.provenance import run_metadata
from absorber_ros.recording import RecordingWriter, open_recording
from absorber_ros.ros.replay_plan import make_plan
from absorber_ros.topics import TOPICS, contract


def write_rigs(path, rigs, *, stored: str | None = None):
    """One recording of the default run published by a rig in each of `rigs` (namespaces), as the nodes do."""
    s = scenario("default")
    res = _default_run()
    n = len(res.trace.columns["t"])
    w = RecordingWriter(path, chunk_size=16 * 1024)
    w.start(run_metadata(s, "passive", **({"namespace": stored} if stored else {})))
    names = {ns: {t.name: c.name for t, c in zip(TOPICS, contract(ns), strict=True)} for ns in rigs}
    for ns in rigs:
        for t, c in zip(TOPICS, contract(ns), strict=True):
            w.add_topic(c.name, t.type, t.qos)
    counts: dict[str, int] = {}
    for k in range(n):
        for topic, t_ns, msg in step_messages(res.trace, k, s.control.step):
            data = cdr(msg, TOPIC_TYPES[topic])
            for ns in rigs:
                w.write(names[ns][topic], data, t_ns)
                counts[names[ns][topic]] = counts.get(names[ns][topic], 0) + 1
    w.finish({"summary": res.metrics, "published_counts": counts})


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("ns")
    plain = d / "plain.mcap"
    write_run(plain)
    a = d / "rig_a.mcap"
    write_rigs(a, ["/rig_a"], stored="/rig_a")
    bare = d / "bare.mcap"  # no namespace in the metadata (an older recorder, `absorber record`): from the topics
    write_rigs(bare, ["/lab/rig_b"])
    two = d / "two.mcap"
    write_rigs(two, ["/rig_a", "/rig_b"])
    return {"plain": plain, "a": a, "bare": bare, "two": two}


def _analyze(capsys, *argv):
    rc, out, err = cli(capsys, "analyze", *argv, "--json")
    return rc, (json.loads(out) if out.strip() else None), err


@pytest.mark.parametrize(("key", "ns"), [("a", "/rig_a"), ("bare", "/lab/rig_b")])
def test_a_namespaced_run_analyses_as_the_default_one(capsys, files, key, ns):
    rc0, ref, _ = _analyze(capsys, str(files["plain"]))
    rc, got, err = _analyze(capsys, str(files[key]))
    assert rc == rc0 == 0, err
    assert got["recording"]["namespace"] == ns and not got["recording"]["missing"]
    for k in ("peak_deceleration", "optimality_ratio", "stop_displacement"):
        assert got[k] == ref[k], k


def test_a_file_with_two_rigs_needs_namespace(capsys, files):
    rc, got, err = _analyze(capsys, str(files["two"]))
    assert rc == 2 and got is None
    assert "/rig_a" in err and "/rig_b" in err and "--namespace" in err and "Traceback" not in err
    rc, got, err = _analyze(capsys, str(files["two"]), "--namespace", "rig_b")
    assert rc == 0, err
    assert got["recording"]["namespace"] == "/rig_b"
    rc, _, err = _analyze(capsys, str(files["two"]), "--namespace", "rig_c")
    assert rc == 2 and "no rig in /rig_c" in err


def test_offline_replay_of_a_namespaced_run(capsys, files):
    rc0, out0, _ = cli(capsys, "replay", str(files["plain"]), "--controller", "passive", "--json")
    rc, out, err = cli(capsys, "replay", str(files["a"]), "--controller", "passive", "--json")
    assert rc == rc0 == 0, err
    a, b = json.loads(out0), json.loads(out)
    assert a["steps"] == b["steps"] > 100 and a["command_diff"] == b["command_diff"]
    rc, _, err = cli(capsys, "replay", str(files["two"]), "--controller", "passive")
    assert rc == 2 and "--namespace" in err
    rc, out, err = cli(capsys, "replay", str(files["two"]), "--controller", "passive", "--namespace", "/rig_a",
                       "--json")
    assert rc == 0 and json.loads(out)["steps"] == a["steps"], err


def test_ros_replay_plan_takes_one_rig(files):
    rec = open_recording(files["two"])
    both = make_plan(rec, None)
    one = make_plan(rec, None, "rig_b")
    assert set(one.topics) == {t.name for t in contract("/rig_b")} and len(one.stream) * 2 == len(both.stream)
    one_truth = make_plan(rec, ["truth"], "rig_b")  # a suffix is unique within the rig
    assert one_truth.topics == ["/rig_b/truth"]
