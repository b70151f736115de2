"""Atomic outputs (issue 27, principle 9): `analyze --out`, `compare --out` and `sweep-report` stage what they write
and put it in place only when all is written. A second report into DIR killed mid-write (SIGKILL, Ctrl-C, a full
disk) leaves DIR's first report whole: never B's figures next to A's report and summary."""

from __future__ import annotations

import errno
import hashlib
import os
import signal
import subprocess
import sys
import time

import pytest
from conftest import ROOT
from faults_support import cli, write_run


def listing(d):
    """{name: sha256} of every file under `d` (hidden staging folders included)."""
    return {str(p.relative_to(d)): hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(d.rglob("*"))
            if p.is_file()}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    d = tmp_path_factory.mktemp("runs")
    a, b = d / "a.mcap", d / "b.mcap"
    write_run(a)
    write_run(b, until=0.6, result="abort")  # another run: other figures, another summary
    return a, b


@pytest.fixture
def report_a(capsys, runs, tmp_path):
    out = tmp_path / "report"
    rc, _, err = cli(capsys, "analyze", str(runs[0]), "--out", str(out))
    assert rc == 0, err
    (out / "notes.txt").write_text("the user's own file")
    return out, listing(out)


def _boom_after_figures(monkeypatch, exc):
    import absorber_ros.analysis.report as rep

    real = rep.write_report

    def fail(r, figs, path):
        real(r, figs, path)  # the report is half there: the figures and report.html written, not the summary
        raise exc

    monkeypatch.setattr(rep, "write_report", fail)


@pytest.mark.parametrize("exc", [KeyboardInterrupt(), OSError(errno.ENOSPC, "No space left on device")])
def test_analyze_interrupted_mid_write_leaves_the_old_report(capsys, monkeypatch, runs, report_a, exc):
    out, before = report_a
    _boom_after_figures(monkeypatch, exc)
    rc, _, err = cli(capsys, "analyze", str(runs[1]), "--out", str(out))
    assert rc in (1, 130), err
    assert listing(out) == before  # A's report, figures and summary, byte for byte; no staging folder left


def test_analyze_killed_mid_write_leaves_the_old_report(runs, report_a):
    out, before = report_a
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    p = subprocess.Popen([sys.executable, "-m", "absorber_ros", "analyze", str(runs[1]), "--out", str(out)],
                         env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        t_end = time.monotonic() + 60
        while time.monotonic() < t_end and p.poll() is None:
            if any(out.glob(".absorber-partial-*/*.png")):  # figures of B being written
                break
            time.sleep(0.01)
        assert p.poll() is None, "analyze ended before it could be killed mid-write"
    finally:
        p.send_signal(signal.SIGKILL)
        p.wait(10)
    after = {k: v for k, v in listing(out).items() if not k.startswith(".absorber-partial-")}
    assert after == before
    # the next analysis clears the dead process's staging folder and replaces A's report as a whole
    r = subprocess.run([sys.executable, "-m", "absorber_ros", "analyze", str(runs[1]), "--out", str(out)], env=env,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 3, r.stderr
    names = set(os.listdir(out))
    assert not any(n.startswith(".absorber-partial-") for n in names)
    assert "notes.txt" in names and (out / "summary.json").read_text() != ""


def test_analyze_into_a_new_folder_appears_whole_or_not_at_all(capsys, monkeypatch, runs, tmp_path):
    out = tmp_path / "new"
    _boom_after_figures(monkeypatch, KeyboardInterrupt())
    rc, _, _ = cli(capsys, "analyze", str(runs[0]), "--out", str(out))
    assert rc == 130
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_compare_interrupted_mid_write_leaves_the_old_figures(capsys, monkeypatch, tmp_path):
    out = tmp_path / "fig"
    base = ("compare", "--controllers", "passive", "--set", "control.step=5e-4", "--out", str(out))
    rc, _, err = cli(capsys, *base)
    assert rc == 0, err
    before = listing(out)
    import absorber_ros.analysis.compare_figures as cf

    calls = []
    real = cf._save

    def fail(plt, fig, path):
        calls.append(path)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(plt, fig, path)

    monkeypatch.setattr(cf, "_save", fail)
    rc, _, _ = cli(capsys, *base[:-2], "--set", "impact.mass=3.0", "--out", str(out))
    assert rc == 130 and len(calls) == 3
    assert listing(out) == before


def test_sweep_report_interrupted_mid_write_leaves_the_old_report(capsys, monkeypatch, tmp_path):
    import textwrap

    from absorber_ros.campaign import load_campaign, run_campaign

    spec = tmp_path / "s.yaml"
    spec.write_text(textwrap.dedent("""\
        set: {control.step: 5.0e-4}
        axes: {impact.mass: [4.0, 5.0], impact.velocity: [4.0, 5.0]}
        strategies: [passive]
        """))
    d = tmp_path / "sweep"
    run_campaign(load_campaign(str(spec)), d, workers=0, report=True)
    before = listing(d)
    assert "report.html" in before and any(k.startswith("map_") for k in before)
    import absorber_ros.campaign.report as rep

    n = []
    real = rep.heatmap_figure

    def fail(*a, **k):
        n.append(1)
        if len(n) == 2:
            raise KeyboardInterrupt
        return real(*a, **k)

    monkeypatch.setattr(rep, "heatmap_figure", fail)
    rc, _, _ = cli(capsys, "sweep-report", str(d), "--x", "impact.velocity", "--y", "impact.mass")
    assert rc == 130 and len(n) == 2
    assert listing(d) == before
