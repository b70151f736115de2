"""`absorber analyze`: the live summary reproduced from the recording alone, figures, report, bad input."""

from __future__ import annotations

import html
import json
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import scenario
from mcap.writer import Writer
from test_recording_support import write_sim_recording

from absorber_ros.analysis import analyze_file
from absorber_ros.cli import main
from absorber_ros.recording import load
from absorber_ros.summary import shown
from absorber_ros.topics import NS

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    d = tmp_path_factory.mktemp("an")
    path = d / "run.mcap"
    live, counts = write_sim_recording(path, scenario("noisy"))
    return path, live, counts


def run_cli(capsys, *argv: str) -> tuple[int, str, str]:
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def test_analyze_reproduces_the_live_summary(recorded, capsys):
    path, live, counts = recorded
    r = analyze_file(str(path))
    assert not r.partial and r.missing == []
    for k, v in live.items():
        assert r.summary[k] == v, k
    rc, out, _err = run_cli(capsys, "analyze", str(path), "--json")
    assert rc == 0
    got = json.loads(out)
    from absorber_ros.cli import json_clean

    assert {k: got[k] for k in live} == json_clean(live)
    assert got["recording"]["complete"] and got["recording"]["recorded_counts"] == counts
    assert got["published_counts"] == counts


def test_analyze_writes_figures_and_report(recorded, tmp_path, capsys):
    path, live, _ = recorded
    rc, out, err = run_cli(capsys, "analyze", str(path), "--out", str(tmp_path))
    assert rc == 0, err
    assert "peak deceleration" in out
    for name in ("valve", "force", "deceleration", "pressures", "temperatures"):
        png = tmp_path / f"{name}.png"
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    page = (tmp_path / "report.html").read_text()
    assert page.count("data:image/png;base64,") == 5 and shown("peak_deceleration", live["peak_deceleration"]) in page
    from absorber_ros.analysis.figures import CAPTIONS

    for name, caption in CAPTIONS.items():  # every figure with its caption, not a one-word label
        assert f'<figure id="fig-{name}">' in page and html.escape(caption) in page, name
    settings = page.split("<h2>How it was made</h2>")[1]
    assert "<th>controller</th><td>" in settings and "<th>control seed</th>" in settings  # a table, read as such
    assert settings.index("<table>") < settings.index('<details id="raw">')  # the raw JSON folded away below
    assert "max-width:100%" in page and "max-width:540px" not in page  # figures at the page's width
    assert json.loads((tmp_path / "summary.json").read_text())["steps"] == live["steps"]


def test_loader_returns_arrays(recorded):
    path, live, counts = recorded
    d = load(path)
    tr = d[f"{NS}/truth"]
    assert len(tr["u"]) == counts[f"{NS}/truth"] == live["steps"]
    assert abs(tr["u"].max() - live["max_displacement"]) < 1e-12
    assert d[f"{NS}/sensors/acceleration"]["accel.linear.x"].shape == tr["u"].shape


def test_truncated_recording_is_analysed_as_far_as_possible(recorded, tmp_path, capsys):
    path, live, _ = recorded
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[: int(path.stat().st_size * 0.5)])
    rc, out, err = run_cli(capsys, "analyze", str(cut), "--json", "--out", str(tmp_path / "fig"))
    assert rc == 3
    got = json.loads(out)
    assert not got["recording"]["complete"] and 0 < got["steps"] < live["steps"]
    assert "truncated" in err and "missing from the recording" in err and "--recover" in err
    assert (tmp_path / "fig" / "report.html").exists()
    fixed = tmp_path / "fixed.mcap"
    rc, out, err = run_cli(capsys, "analyze", str(cut), "--recover", str(fixed), "--json")
    assert rc == 3 and "recovered" in err and json.loads(out)["steps"] == got["steps"]
    assert "--recover" not in err.replace(f"--recover {fixed}", ""), err  # recovered: no advice to recover it again
    assert "truncated or damaged at byte" in err  # what the damage cost is still said


def test_minimal_metadata_recomputes_the_oracle(tmp_path):
    path = tmp_path / "minimal.mcap"
    live, _ = write_sim_recording(path, scenario("elastic"), full_metadata=False)
    r = analyze_file(str(path))
    assert "oracle" not in r.recording.run_metadata()
    assert {k: r.summary[k] for k in live} == live


def test_missing_topics_are_named(tmp_path, capsys):
    path = tmp_path / "partial.mcap"
    write_sim_recording(path, scenario(), skip_topics=(f"{NS}/controller/signals", f"{NS}/valve/command"))
    rc, out, err = run_cli(capsys, "analyze", str(path), "--json")
    assert rc == 3
    assert f"{NS}/controller/signals (not recorded)" in err and f"{NS}/valve/command" in err
    assert json.loads(out)["peak_deceleration"] > 0


def test_no_truth_still_plots_sensors(tmp_path, capsys):
    path = tmp_path / "notruth.mcap"
    write_sim_recording(path, scenario(), skip_topics=(f"{NS}/truth",))
    rc, out, err = run_cli(capsys, "analyze", str(path), "--json", "--out", str(tmp_path / "f"))
    assert rc == 3 and json.loads(out)["recording"]["complete"]
    assert "no ground truth" in err
    assert (tmp_path / "f" / "pressures.png").exists() and not (tmp_path / "f" / "force.png").exists()


def _foreign(path: Path, profile: str = "") -> None:
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start(profile=profile, library="someone else")
        sid = w.register_schema("Pose", "jsonschema", b"{}")
        cid = w.register_channel("/pose", "json", sid)
        w.add_message(cid, 1, b"{}", 1)
        w.finish()


@pytest.mark.parametrize("kind, expect", [
    ("text", "not an MCAP file"), ("empty", "not an MCAP file"), ("foreign", "profile is ''"),
    ("foreign_ros2", "no /absorber/ topics"), ("missing", "no such file"),
])
def test_bad_input_gets_a_clear_error(tmp_path, capsys, kind, expect):
    f = tmp_path / "in.mcap"
    if kind == "text":
        f.write_text("t,u\n0,0\n")
    elif kind == "empty":
        f.write_bytes(b"")
    elif kind == "foreign":
        _foreign(f)
    elif kind == "foreign_ros2":
        _foreign(f, "ros2")
    rc, out, err = run_cli(capsys, "analyze", str(f))
    assert rc == 2 and out == ""
    assert expect in err and str(f) in err and err.startswith("absorber analyze: error:")


def test_bad_input_no_traceback_in_a_real_process(tmp_path):
    f = tmp_path / "x.mcap"
    f.write_bytes(b"\x89MCAP0\r\n\x01\xff\xff\xff\xff\x00\x00\x00\x00garbage")
    r = subprocess.run([sys.executable, "-m", "absorber_ros", "analyze", str(f)], cwd=ROOT, capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 2 and "Traceback" not in r.stderr and "error:" in r.stderr, r.stderr


@pytest.mark.parametrize("t_imp, step", [(0.0005, 1e-4), (0.0, 1e-4), (0.00123, 5e-5), (0.001, 2e-4)])
def test_impact_time_matches_the_plant(t_imp, step):
    from absorber_ros.analysis.reconstruct import impact_time_of
    from absorber_ros.physics.plant import Plant

    s = scenario("default", **{"impact.time": t_imp, "control.step": step})
    assert impact_time_of(s) == Plant(s).impact_time


@pytest.mark.parametrize("n_bytes, expect", [(20, "no intact MCAP header"), (3000, "no chunk was complete")])
def test_file_cut_before_any_chunk(recorded, tmp_path, capsys, n_bytes, expect):
    path, _live, _counts = recorded
    f = tmp_path / "tiny.mcap"
    f.write_bytes(path.read_bytes()[:n_bytes])
    rc, out, err = run_cli(capsys, "analyze", str(f))
    assert rc == 2 and out == "" and expect in err and "truncated" in err
