"""`sweep-report` on a results directory whose results.parquet is another campaign's (copied in, or a sweep of
another spec): refused naming what does not match, exit 2, nothing written (issue 27 row "foreign results.parquet";
the old report said "3 of 810 runs, 0 errors" with no figures and exit 0)."""

from __future__ import annotations

import shutil
import textwrap

import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from faults_support import cli

from absorber_ros.campaign import load_campaign, run_campaign

COARSE = "set: {control.step: 5.0e-4}\n"


def _sweep(tmp_path, name, body):
    spec = tmp_path / f"{name}.yaml"
    spec.write_text(textwrap.dedent(COARSE + body))
    out = tmp_path / name
    run_campaign(load_campaign(str(spec)), out, workers=0)
    return out


@pytest.fixture(scope="module")
def two(tmp_path_factory):
    d = tmp_path_factory.mktemp("sweeps")
    a = _sweep(d, "a", "axes: {impact.mass: [4.0, 5.0], impact.velocity: [4.0, 5.0]}\nstrategies: [passive]\n")
    b = _sweep(d, "b", "axes: {impact.mass: [3.0, 6.0]}\nstrategies: [passive, constant_valve]\n")
    return a, b


def _listing(d):
    return sorted((p.name, p.stat().st_size) for p in d.iterdir())


def test_a_sweeps_own_results_report(capsys, two):
    a, _ = two
    rc, out, err = cli(capsys, "sweep-report", str(a))
    assert rc == 0, err
    assert "4 of 4 runs" in (a / "report.html").read_text()


def test_another_campaigns_parquet_is_refused(capsys, two, tmp_path):
    a, b = two
    c = tmp_path / "c"
    shutil.copytree(a, c)
    for p in c.glob("map_*.png"):
        p.unlink()
    (c / "report.html").unlink(missing_ok=True)
    shutil.copy(b / "results.parquet", c / "results.parquet")
    before = _listing(c)
    rc, _, err = cli(capsys, "sweep-report", str(c))
    assert rc == 2, err
    assert "results.parquet" in err and "another campaign" in err and "Traceback" not in err
    assert _listing(c) == before


def test_a_foreign_table_without_a_fingerprint_is_refused_by_its_columns(capsys, two, tmp_path):
    """A parquet written by something else (no fingerprint): the rows must be this campaign's strategies, axes and
    run numbers."""
    a, _ = two
    c = tmp_path / "c"
    shutil.copytree(a, c)
    (c / "journal.jsonl").unlink()
    pq.write_table(pa.table({"run": [0, 1, 2], "hash": ["x", "y", "z"], "strategy": ["foo"] * 3,
                             "optimality_ratio": [1.0, 1.1, 1.2]}), c / "results.parquet")
    rc, _, err = cli(capsys, "sweep-report", str(c))
    assert rc == 2, err
    assert "results.parquet" in err and "Traceback" not in err
    assert "impact.mass" in err or "foo" in err
