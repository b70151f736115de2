"""Campaigns: spec validation, expansion, row equality with `absorber sim`, error rows, the report."""

from __future__ import annotations

import contextlib
import html
import io
import json
import math
import os
import re
import shlex
import statistics
import subprocess
import sys
import textwrap
import time
import warnings
from pathlib import Path

import pytest
import yaml

pytest.importorskip("pyarrow")

from absorber_ros import cli  # noqa: E402
from absorber_ros.campaign import (  # noqa: E402
    CampaignError,
    CampaignWarning,
    load_campaign,
    read_results,
    run_campaign,
)
from absorber_ros.campaign.report import (  # noqa: E402
    cell_grid,
    distinct_values,
    error_runs,
    heatmap_figure,
    reproduce_base,
    sim_command,
    strategy_summary,
    write_report,
)
from absorber_ros.campaign.runner import batches, task_runs  # noqa: E402
from absorber_ros.campaign.spec import MAX_RUNS, strategy_names  # noqa: E402
from absorber_ros.campaign.store import iter_journal, read_spec_doc  # noqa: E402
from absorber_ros.control import controller_names  # noqa: E402
from absorber_ros.errors import ScenarioError  # noqa: E402
from absorber_ros.provenance import code_identity  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
COARSE = "set: {control.step: 5.0e-4}\n"
"""A coarse control step (77 steps per impact) keeps every campaign test at a few seconds."""
TIMING = ("controller_step_us.median", "controller_step_us.p99", "controller_step_us.max", "wall_s", "cpu_s")
"""Measured wall times: the only columns that differ between two runs of the same campaign."""


def write_spec(tmp_path: Path, body: str, name: str = "spec.yaml") -> Path:
    p = tmp_path / name
    p.write_text(textwrap.dedent(body))
    return p


def same_numbers(a: object, b: object, key: str) -> None:
    if isinstance(a, float) and isinstance(b, float):
        assert math.isclose(a, b, rel_tol=1e-12, abs_tol=1e-12), (key, a, b)
    else:
        assert a == b, (key, a, b)


# ----------------------------------------------------------------------------- validation

BAD_SPECS = [
    ("colour: red\n", "`colour`: unknown key"),
    ("axes: {impact.mas: [3.0]}\n", "`impact.mas`: unknown key"),
    ("axes: {impact.mass: [3.0, -1.0]}\n", "`impact.mass`: -1 kg is out of range"),
    ("axes: {impact.velocity: {linspace: [3, 6]}}\n", "`axes.impact.velocity.linspace`: expected [lo, hi, n]"),
    ("axes: {impact.velocity: {logspace: [0, 6, 3]}}\n", "logspace needs lo > 0"),
    ("axes: {impact.velocity: {linspace: [3, 6, 0]}}\n", "`axes.impact.velocity.linspace[2]`"),
    ("axes: {impact.mass: []}\n", "`axes.impact.mass`: an axis needs at least one value"),
    ("axes: {impact.mass: [3, 4.0, 3.0]}\n",
     "`axes.impact.mass`: values #0 (impact.mass=3) and #2 (impact.mass=3.0) give the same scenario"),
    ("axes: {impact.mass: {linspace: [3, 3, 2]}}\n", "`axes.impact.mass`: values #0"),
    ("axes: {disturbance.stiffness: [0, 2000, 0.0], disturbance.damping: [0, 0, 0]}\n"
     "zip: [[disturbance.stiffness, disturbance.damping]]\n", "`zip[0]`: values #0 (disturbance.stiffness=0, "
     "disturbance.damping=0) and #2"),
    ("axes: {valve.area_max: [2.0e-5, 5.0e-6]}\n", "`passive.area`"),
    ("axes: {impact.mass: [3.0, 4.0], impact.velocity: [3.0]}\nzip: [[impact.mass, impact.velocity]]\n",
     "need the same number of values"),
    ("axes: {impact.mass: [3.0]}\nzip: [[impact.mass, impact.speed]]\n", "'impact.speed' is not an axis"),
    ("strategies: [assumed_kinematics, pid]\n", "`strategies[1]`: 'pid' is not one of"),
    ("seeds: 0\n", "`seeds`: a count of seeds must be in [1, 1000000], got 0"),
    ("seeds: 10000000\n", "`seeds`: a count of seeds must be in [1, 1000000], got 10000000"),
    ("axes: {impact.mass: {linspace: [3, 6, 1000000000]}}\n",  # refused before 10^9 values are made (24 GB)
     "`axes.impact.mass.linspace[2]`: the number of values must be an integer in [1, 1000000], got 1000000000"),
    ("axes: {impact.velocity: {logspace: [3, 6, 1000001]}}\n", "`axes.impact.velocity.logspace[2]`"),
    ("seeds: [1, -2]\n", "`seeds[1]`"),
    ("timeout: 0\n", "`timeout`: a run's wall-time limit in seconds must be a number in (0, 86400], got 0"),
    ("timeout: .inf\n", "`timeout`: a run's wall-time limit"),
    ("timeout: soon\n", "`timeout`: a run's wall-time limit"),
    ("seeds: [1, x]\n", "`seeds[1]`: expected an integer seed, got 'x'"),
    ("seeds: [1, 2.5]\n", "`seeds[1]`: expected an integer seed, got 2.5"),
    ("base: nowhere\n", "`scenario`: 'nowhere' is neither a file nor a known scenario"),
    ("set: {impact.mass: 0.0}\n", "`impact.mass`: 0 kg is out of range"),
    ("batch: 0\n", "`batch`"),
    ("axes: {impact.mass: [3.0, 4.0], impact: [{mass: 3.0}]}\n",  # two runs, which mass each had unclear
     "`axes.impact`: overlaps 'impact.mass' in an axis"),
    ("set: {impact: {velocity: 4.0}}\naxes: {impact.mass: [3.0]}\n", None),  # disjoint: fine
    ("base: noisy\naxes: {control: [{seed: 3}]}\nseeds: 2\n", "`axes.control`: use `seeds:` or a control.seed axis"),
    ("scheduler: garbage\n", "`scheduler`: expected a Dask scheduler's address [SCHEME://]HOST:PORT"),
]


@pytest.mark.parametrize(("body", "message"), BAD_SPECS)
def test_bad_spec_names_the_key(tmp_path: Path, body: str, message: str | None) -> None:
    if message is None:
        load_campaign(write_spec(tmp_path, body))
        return
    with pytest.raises((CampaignError, ScenarioError)) as exc:
        load_campaign(write_spec(tmp_path, body))
    assert message in str(exc.value)


def test_a_scenario_file_given_as_the_spec_is_named_as_one(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    scenario = ROOT / "scenarios" / "default.yaml"
    assert cli.main(["sweep", str(scenario), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "`gas`: unknown key" in err and f"{scenario} looks like a scenario file: a campaign names its scenario in " \
        "`base:`" in err
    assert not (tmp_path / "out").exists()


def test_bad_spec_exits_2_with_nothing_run_or_written(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    spec = write_spec(tmp_path, COARSE + "axes: {impact.mass: [3.0, 1.0e5]}\n")
    out = tmp_path / "out"
    assert cli.main(["sweep", str(spec), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "absorber sweep: error: `impact.mass`: 100000 kg is out of range; allowed (0, 10000] kg" in err
    assert not out.exists()
    assert cli.main(["sweep", str(spec), "--out", str(out), "--set", "impact.velocity=-3"]) == 2
    assert "`impact.velocity`" in capsys.readouterr().err and not out.exists()


@pytest.mark.parametrize(("content", "message"), [
    (b"axes: {impact.mass: [3.0]}\n# \xff\n", "is not UTF-8 text (byte 29, line 2: b'\\xff'); save it as UTF-8"),
    (b"", "is empty; a campaign spec names at least its `axes:` or `strategies:`"),
    (b"# only a comment\n", "is empty; a campaign spec names"),
    (b"- impact.mass\n", "must hold a mapping at the top level, not a list"),
    (b"axes: {impact.mass: [3.0\n", "is not valid YAML"),
    (b"a" * (2 << 20), "is 2097152 bytes; a campaign spec is at most 1048576"),
    (None, "is a folder, not a campaign spec"),
], ids=["not-utf8", "empty", "comment-only", "list", "broken-yaml", "huge", "folder"])
def test_a_spec_file_that_is_not_a_spec_is_refused_by_name(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                           content: bytes | None, message: str) -> None:
    spec = tmp_path / "spec.yaml"
    if content is None:
        spec.mkdir()
    else:
        spec.write_bytes(content)
    out = tmp_path / "out"
    assert cli.main(["sweep", str(spec), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("absorber sweep: error: `campaign`: ") and message in err, err
    assert "Traceback" not in err and not out.exists()


@pytest.mark.parametrize("address", ["garbage", "", "tcp://h:99999", "http://h:80", "tcp://10.0.0.5:8786 ",
                                     "tcp://:8786"])
def test_a_scheduler_address_that_is_not_one_is_refused_before_anything(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], address: str) -> None:
    """On the command line (an empty one ran the local pool; `garbage` gave a ValueError traceback) and in the
    spec: refused, naming the form, nothing run or written."""
    spec = write_spec(tmp_path, COARSE + "axes: {impact.mass: [4.0]}\nstrategies: [passive]\n")
    out = tmp_path / "out"
    assert cli.main(["sweep", str(spec), "--out", str(out), "--scheduler", address, "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "`--scheduler`: expected a Dask scheduler's address [SCHEME://]HOST:PORT" in err and repr(address) in err
    in_spec = write_spec(tmp_path, COARSE + f"axes: {{impact.mass: [4.0]}}\nstrategies: [passive]\n"
                                            f"scheduler: {json.dumps(address)}\n", "in_spec.yaml")
    assert cli.main(["sweep", str(in_spec), "--out", str(out), "--quiet"]) == 2
    assert "`scheduler`: expected a Dask scheduler's address" in capsys.readouterr().err
    assert not out.exists()


def test_workers_with_a_scheduler_is_refused_and_beats_the_specs_scheduler(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """--workers and --scheduler together: one of them would be ignored, so refused; --workers with a spec that
    names a scheduler runs the local pool (the command line over the spec), without trying the cluster."""
    spec = write_spec(tmp_path, COARSE + "axes: {impact.mass: [4.0]}\nstrategies: [passive]\n"
                                         "scheduler: tcp://127.0.0.1:9\n")
    out = tmp_path / "out"
    argv = ["sweep", str(spec), "--out", str(out), "--quiet", "--no-report"]
    assert cli.main([*argv, "--scheduler", "tcp://127.0.0.1:9", "--workers", "2"]) == 2
    assert "`--workers`: sizes the local pool; with --scheduler (or a client) the cluster's workers run the sweep" in \
        capsys.readouterr().err
    with pytest.raises(CampaignError, match=r"`--workers`: sizes the local pool; with --scheduler \(or a client\)"):
        run_campaign(load_campaign(spec), out, client=object(), workers=1)  # checked before the client is used
    assert not out.exists()
    t0 = time.monotonic()
    assert cli.main([*argv, "--workers", "0"]) == 0
    assert time.monotonic() - t0 < 10 and read_results(out).num_rows == 1


@pytest.mark.parametrize("workers", ["-1", "100000"])
def test_a_worker_count_out_of_range_is_refused_before_anything_runs(tmp_path: Path, workers: str,
                                                                     capsys: pytest.CaptureFixture[str]) -> None:
    spec = write_spec(tmp_path, COARSE + "axes: {impact.mass: [4.0]}\nstrategies: [passive]\n")
    out = tmp_path / "out"
    assert cli.main(["sweep", str(spec), "--out", str(out), "--workers", workers, "--quiet"]) == 2
    top = 4 * (os.cpu_count() or 1)
    assert f"`--workers`: must be an integer in [0, {top}] on this {os.cpu_count()}-core machine" in \
        capsys.readouterr().err
    assert not out.exists()


@pytest.mark.parametrize("workers", ["2", 2.5, True])
def test_a_worker_count_of_another_type_is_refused_by_the_python_api(tmp_path: Path, workers: object) -> None:
    """`run_campaign(workers="2")` compared a str with ints (a TypeError); now the field is named."""
    spec = load_campaign(write_spec(tmp_path, COARSE + "axes: {impact.mass: [4.0]}\nstrategies: [passive]\n"))
    match = r"`--workers`: must be an integer in \[0, .* got " + re.escape(repr(workers))
    with pytest.raises(CampaignError, match=match):
        run_campaign(spec, tmp_path / "out", workers=workers)  # type: ignore[arg-type]
    assert not (tmp_path / "out").exists()


def test_an_axis_or_seed_list_of_over_a_million_values_is_refused_even_with_yes() -> None:
    from absorber_ros.campaign import parse_spec

    many = [3.0 + 1e-7 * i for i in range(1_000_001)]
    with pytest.raises(CampaignError, match=r"`axes.impact.mass`: an axis holds at most 1000000 values, got 1000001"):
        parse_spec({"axes": {"impact.mass": many}}, yes=True)
    with pytest.raises(CampaignError, match=r"`seeds`: a list of at most 1000000 seeds, got 1000001"):
        parse_spec({"seeds": list(range(1_000_001))}, yes=True)


def test_more_than_a_million_runs_needs_yes(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    spec = write_spec(tmp_path, "axes: {impact.mass: {linspace: [1, 9, 1001]}, "
                                "impact.velocity: {linspace: [3, 6, 1000]}}\n")
    with pytest.raises(CampaignError, match="1001000 runs is more than 1000000; pass --yes"):
        load_campaign(spec)
    s = load_campaign(spec, yes=True)
    assert s.n_runs == 1001 * 1000 > MAX_RUNS
    out = tmp_path / "out"
    assert cli.main(["sweep", str(spec), "--out", str(out)]) == 2
    assert "1001000 runs is more than 1000000; pass --yes" in capsys.readouterr().err
    assert not out.exists()
    with pytest.raises(CampaignError, match="1001000 runs is more"):
        run_campaign(s, out)
    assert not out.exists()
    # one axis of a million values and one more: refused before each value's scenario is built (that took
    # 3.5 min), and before the values are made, --yes or not
    one = write_spec(tmp_path, "axes: {impact.mass: {linspace: [1, 9, 1000001]}}\n", "one.yaml")
    for yes in ([], ["--yes"]):
        assert cli.main(["sweep", str(one), "--out", str(out), *yes]) == 2
        assert "the number of values must be an integer in [1, 1000000], got 1000001" in capsys.readouterr().err
    assert not out.exists()


def test_a_zip_groups_values_are_checked_together(tmp_path: Path) -> None:
    """Valve range and passive area moving together: each pair is a valid scenario, the smaller range alone
    with the base's area is not."""
    body = ("axes: {valve.area_max: [2.0e-5, 5.0e-6], passive.area: [1.0e-5, 4.0e-6]}\n"
            "strategies: [passive]\n")
    assert load_campaign(write_spec(tmp_path, body + "zip: [[valve.area_max, passive.area]]\n")).n_runs == 2
    with pytest.raises(ScenarioError, match="`passive.area`"):
        load_campaign(write_spec(tmp_path, body, "product.yaml"))  # the product pairs 5e-6 with 1e-5


def test_expansion_product_zip_strategies_seeds(tmp_path: Path) -> None:
    s = load_campaign(write_spec(tmp_path, """\
        axes:
          impact.mass: {linspace: [3, 5, 3]}
          disturbance.stiffness: [0.0, 2000.0, 0.0]
          impact.velocity: {logspace: [3, 6, 2]}
          disturbance.damping: [0.0, 0.0, 40.0]
        zip: [[disturbance.stiffness, disturbance.damping]]
        strategies: [assumed_kinematics, passive_tuned]
        seeds: [4, 9]
        """))
    runs = list(s.runs())
    assert s.n_runs == len(runs) == 3 * 3 * 2 * 2 * 2
    assert [r.index for r in runs] == list(range(len(runs)))
    pairs = {(dict(r.values)["disturbance.stiffness"], dict(r.values)["disturbance.damping"]) for r in runs}
    assert pairs == {(0.0, 0.0), (2000.0, 0.0), (0.0, 40.0)}
    assert {dict(r.values)["impact.velocity"] for r in runs} == {3.0, 6.0}
    assert runs[0].strategy == runs[1].strategy == "assumed_kinematics" and (runs[0].seed, runs[1].seed) == (4, 9)
    assert runs[2].strategy == "passive_tuned" and runs[0].values == runs[3].values
    hashes = [h for _, h, _, _ in task_runs(s)]
    assert len(set(hashes)) == len(hashes)
    assert hashes == [h for _, h, _, _ in task_runs(load_campaign(tmp_path / "spec.yaml"))]


@pytest.mark.parametrize(("body", "note"), [
    ("seeds: 3\n", "`seeds`: no run of this campaign draws from its seed (no sensor has noise or dropout), so each "
                   "point's 3 seeds give the same run 3 times"),
    ("axes: {control.seed: [1, 2]}\n", "`axes.control.seed`: no run of this campaign draws from its seed"),
    ("seeds: 1\n", None),
    ("base: noisy\nseeds: 3\n", None),
    ("axes: {sensors.pressure.noise: [0.0, 500.0]}\nseeds: 3\n", None),  # some points draw: no note
    ("axes: {sensors.displacement.dropout: [0.0, 0.1]}\nseeds: 3\n", None),
    ("set: {sensors.pressure.noise: 500.0, sensors.pressure.enabled: false}\nseeds: 3\n", "3 seeds give the same run"),
])
def test_seeds_that_no_run_draws_from_are_noted(tmp_path: Path, body: str, note: str | None) -> None:
    """Seeds vary only the sensors' noise and dropout: over ideal sensors a Monte Carlo repeats one run."""
    notes = load_campaign(write_spec(tmp_path, "strategies: [passive]\n" + body)).notes
    if note is None:
        assert notes == ()
    else:
        assert len(notes) == 1 and note in notes[0] and "use a noisy base" in notes[0]


def test_the_note_is_a_warning_from_python_and_a_line_from_the_cli(tmp_path: Path,
                                                                    capsys: pytest.CaptureFixture[str]) -> None:
    spec = write_spec(tmp_path, COARSE + "strategies: [passive]\nseeds: 2\n")
    with pytest.warns(CampaignWarning, match="2 seeds give the same run 2 times"):
        table = run_campaign(load_campaign(spec), tmp_path / "api", workers=0)
    assert table.num_rows == 2
    with warnings.catch_warnings():
        warnings.simplefilter("error", CampaignWarning)  # the CLI prints it once, as a note, not as a warning too
        assert cli.main(["sweep", str(spec), "--out", str(tmp_path / "cli"), "--workers", "0", "--quiet",
                         "--no-report"]) == 0
    assert "absorber sweep: note: `seeds`: no run of this campaign draws from its seed" in capsys.readouterr().err


def test_strategies_all_is_the_registry_but_the_reference_plus_passive_tuned(tmp_path: Path) -> None:
    s = load_campaign(write_spec(tmp_path, "strategies: all\n"))
    reference = controller_names("reference")
    assert set(reference) <= set(strategy_names())
    assert s.strategies == (*(n for n in controller_names() if n not in reference), "passive_tuned")
    assert set(s.strategies) == set(strategy_names()) - set(reference)


# ----------------------------------------------------------------------------- runs

@pytest.fixture(scope="module")
def noisy_sweep(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, object]:
    d = tmp_path_factory.mktemp("noisy")
    spec = write_spec(d, """\
        set: {control.step: 5.0e-4}
        name: noisy-small
        base: noisy
        axes:
          impact.mass: [3.0, 6.0]
          impact.velocity: {linspace: [3.5, 5.5, 3]}
        strategies: [two_stage, passive_tuned, aia]
        seeds: [3, 11]
        """)
    table = run_campaign(load_campaign(spec), d / "out", workers=2)
    return d / "out", table


def sim_json(command: list[str]) -> dict:
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert cli.main(command) == 0
    return json.loads(buf.getvalue())


def test_rows_equal_absorber_sim(noisy_sweep: tuple[Path, object]) -> None:
    out, table = noisy_sweep
    rows = table.to_pylist()
    assert len(rows) == 2 * 3 * 3 * 2 and [r["run"] for r in rows] == list(range(len(rows)))
    assert not any(r["error"] for r in rows)
    doc = read_spec_doc(out)
    for r in rows[::5]:  # every strategy and both seeds are among the sampled rows
        cmd = sim_command(doc, r).split()
        assert cmd[:2] == ["absorber", "sim"]
        ref = sim_json(cmd[1:])
        flat = {f"{k}.{kk}" if isinstance(v, dict) else k: vv
                for k, v in ref.items() for kk, vv in (v.items() if isinstance(v, dict) else [(None, v)])}
        for k, v in flat.items():
            if k not in TIMING:
                same_numbers(r[k], v, k)
        assert f"control.seed={r['seed']}" in cmd and r["seed"] in (3, 11)
    tuned = [r for r in rows if r["strategy"] == "passive_tuned"]
    assert all(r["controller"] == "passive" and r["tuned_area"] > 0 for r in tuned)
    assert all(r["tuned_area"] is None for r in rows if r["strategy"] != "passive_tuned")


def reproduces(command: str, row: dict) -> None:
    """`command` (a report's `absorber sim ...`) run as a real process gives `row`'s numbers."""
    cmd = command.split()
    proc = subprocess.run([sys.executable, "-m", "absorber_ros", *cmd[1:]], capture_output=True, text=True,
                          cwd=ROOT, timeout=120)
    assert proc.returncode == 0, proc.stderr
    ref = json.loads(proc.stdout)
    for k in ("peak_deceleration", "optimality_ratio", "max_displacement", "valve_total_variation", "seed"):
        same_numbers(row[k], ref[k], k)


def test_reproduce_command_runs_as_a_real_process(noisy_sweep: tuple[Path, object]) -> None:
    out, table = noisy_sweep
    row = table.to_pylist()[7]
    reproduces(sim_command(read_spec_doc(out), row), row)


def test_reproduce_commands_survive_an_edited_base_file(tmp_path: Path) -> None:
    """A base scenario file edited (or moved) after the sweep: the report's commands load the directory's copy of
    the base the runs had, and still reproduce each row exactly; while the file still gives it, they name it."""
    base = tmp_path / "mybase.yaml"
    base.write_text("base: noisy\nimpact: {mass: 4.0}\ncontrol: {step: 5.0e-4}\n")
    spec = write_spec(tmp_path, """\
        base: mybase.yaml
        axes: {impact.velocity: [4.0, 5.0]}
        strategies: [constant_valve]
        seeds: [2]
        """)
    out = tmp_path / "out"
    table = run_campaign(load_campaign(spec), out, workers=0)
    doc = read_spec_doc(out)
    assert reproduce_base(out, doc) == str(base)
    base.write_text("base: noisy\nimpact: {mass: 4.5}\ncontrol: {step: 5.0e-4}\n")
    assert reproduce_base(out, doc) == str(out / "base_scenario.yaml")
    page = write_report(out)["html"].read_text()
    assert f"absorber sim --scenario {out / 'base_scenario.yaml'} --set impact.velocity=" in page
    for row in table.to_pylist():
        reproduces(sim_command(doc, row, reproduce_base(out, doc)), row)
    base.unlink()
    assert reproduce_base(out, doc) == str(out / "base_scenario.yaml")


def test_read_results_and_files(noisy_sweep: tuple[Path, object]) -> None:
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq

    out, table = noisy_sweep
    assert read_results(out).equals(table)
    assert pq.read_table(out / "results.parquet").equals(table)
    csv = pacsv.read_csv(out / "results.csv")
    assert csv.num_rows == table.num_rows and csv.column_names == table.column_names
    assert csv.column("optimality_ratio").to_pylist() == table.column("optimality_ratio").to_pylist()
    doc = read_spec_doc(out)
    assert doc["campaign"]["seeds"] == [3, 11] and doc["version"] and doc["runs"] == table.num_rows


def test_report_heatmap_shape_and_files(noisy_sweep: tuple[Path, object]) -> None:
    import matplotlib.image as mpimg

    out, table = noisy_sweep
    written = write_report(out, x="impact.velocity", y="impact.mass")
    assert written["x"] == "impact.velocity" and written["y"] == "impact.mass"
    for metric in ("optimality_ratio", "max_displacement", "valve_total_variation"):
        for stat in ("median", "p95"):
            img = mpimg.imread(out / f"map_{metric}_{stat}.png")
            assert img.ndim == 3 and img.shape[0] > 100 and img.shape[1] > 300
    grid, infeasible, bottomed = cell_grid(table, "optimality_ratio", "impact.velocity", "impact.mass",
                                           [3.5, 4.5, 5.5], [3.0, 6.0], "two_stage")
    assert grid.shape == infeasible.shape == bottomed.shape == (2, 3)
    rows = [r for r in table.to_pylist() if r["strategy"] == "two_stage" and r["impact.mass"] == 6.0
            and r["impact.velocity"] == 4.5]
    assert len(rows) == 2 and grid[1, 1] == statistics.median(r["optimality_ratio"] for r in rows)
    page = (out / "report.html").read_text()
    worst = page.split("The worst runs of each strategy")[1]
    assert page.count("<figure>") == 6 and worst.count("absorber sim --scenario noisy") == 3 * 5
    for st in ("two_stage", "passive_tuned", "aia"):  # each strategy's own worst, however far off a baseline is
        assert worst.count(f"<td>{st}</td>") == 5, st
    assert "Per strategy, over all its runs" in page
    with pytest.raises(CampaignError, match="`--x`: 'impact.speed' is not an axis"):
        write_report(out, x="impact.speed")


def test_report_axes_must_differ_and_old_maps_do_not_stay(noisy_sweep: tuple[Path, object]) -> None:
    out, _ = noisy_sweep
    with pytest.raises(CampaignError, match="`--y`: 'impact.mass' is the axis on x as well"):
        write_report(out, x="impact.mass", y="impact.mass")
    stale = out / "map_optimality_ratio_p99.png"
    stale.write_bytes(b"not a map of this report")
    write_report(out)
    assert not stale.exists() and len(list(out.glob("map_*.png"))) == 6


def test_a_zipped_axis_maps_each_of_its_values_once() -> None:
    import pyarrow as pa

    k, c = [0.0, 2000.0, 0.0], [0.0, 0.0, 40.0]  # robustness.yaml's zip group
    table = pa.Table.from_pylist([{"strategy": "s", "disturbance.stiffness": kk, "disturbance.damping": cc,
                                   "optimality_ratio": 1.0 + kk / 1e4 + cc / 100, "feasible": True, "bottomed": False}
                                  for kk, cc in zip(k, c, strict=True)])
    xs, ys = distinct_values(c), distinct_values(k)
    assert xs == [0.0, 40.0] and ys == [0.0, 2000.0]
    grid, _, _ = cell_grid(table, "optimality_ratio", "disturbance.damping", "disturbance.stiffness", xs, ys, "s")
    assert grid[0, 0] == 1.0 and grid[1, 0] == 1.2 and grid[0, 1] == 1.4 and math.isnan(grid[1, 1])


def test_strategy_summary_pools_every_run_of_a_strategy(noisy_sweep: tuple[Path, object]) -> None:
    _, table = noisy_sweep
    rows = table.to_pylist()  # type: ignore[attr-defined]
    summary = {r["strategy"]: r for r in strategy_summary(table, ["two_stage", "passive_tuned", "aia"])}
    for st, r in summary.items():
        mine = [x for x in rows if x["strategy"] == st]
        ratios = [x["optimality_ratio"] for x in mine]
        assert r["runs"] == len(mine) == 12 and r["errors"] == 0
        assert r["bottomed"] == sum(x["bottomed"] for x in mine)
        assert r["optimality_ratio.median"] == statistics.median(ratios)
        assert r["optimality_ratio.max"] == max(ratios)
        assert r["max_displacement.max"] == pytest.approx(1e3 * max(x["max_displacement"] for x in mine))


def test_a_campaign_without_axes_reports_its_table_and_no_maps(tmp_path: Path) -> None:
    spec = write_spec(tmp_path, """\
        base: noisy
        set: {control.step: 5.0e-4}
        strategies: [passive]
        seeds: 2
        """)
    out = tmp_path / "out"
    run_campaign(load_campaign(spec), out, workers=0)
    written = write_report(out)
    page = written["html"].read_text()
    assert written["figures"] == {} and "<figure>" not in page
    assert "no axes, so there is nothing to map" in page and "<td>passive</td><td>2</td><td>0</td>" in page


def test_a_map_marks_its_cells_and_one_value_has_a_readable_colour_bar() -> None:
    import pyarrow as pa
    from matplotlib.collections import PatchCollection

    table = pa.Table.from_pylist([{"strategy": "s", "impact.mass": m, "valve_total_variation": 1.25,
                                   "feasible": m > 4.0, "bottomed": m > 4.0} for m in (3.0, 5.0)])
    fig = heatmap_figure(table, "valve_total_variation", "tv", 1.0, "impact.mass", None, [3.0, 5.0], [], ["s"],
                         "median", "{:.3f}")
    bar = fig.axes[-1]
    assert [t.get_text() for t in bar.get_yticklabels()] == ["1.250"]
    texts = sorted(t.get_text() for t in fig.axes[0].texts)
    marks = [c.get_offsets().tolist() for c in fig.axes[0].collections if c.get_label() == "bottomed"]
    hatched = [[p.get_extents().x0 for p in c.get_paths()] for c in fig.axes[0].collections
               if isinstance(c, PatchCollection)]
    import matplotlib.pyplot as plt

    plt.close(fig)
    assert texts == ["1.250", "1.250"] and marks == [[[1.0, 0.0]]]  # x = 5 kg (column 1) bottomed
    assert hatched == [[-0.5]]  # x = 3 kg (column 0) infeasible


def test_error_rows_are_counted_and_the_campaign_goes_on(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    spec = write_spec(tmp_path, """\
        set: {control.step: 5.0e-4, disturbance.custom: "tests.campaign_laws:fails_above_4_mps"}
        axes: {impact.velocity: [3.0, 5.0]}
        strategies: [assumed_kinematics, passive, passive_tuned]
        """)
    out = tmp_path / "out"
    assert cli.main(["sweep", str(spec), "--out", str(out), "--workers", "0", "--quiet"]) == 0
    assert "6 runs" in capsys.readouterr().out
    rows = read_results(out).to_pylist()
    bad = [r for r in rows if r["error"]]
    assert [r["impact.velocity"] for r in bad] == [5.0, 5.0, 5.0]
    assert all("ValueError: force law defined for v <= 4 m/s" in r["error"] for r in bad)
    assert all(r["optimality_ratio"] is None for r in bad)
    good = [r for r in rows if not r["error"]]
    assert len(good) == 3 and all(r["optimality_ratio"] > 1.0 for r in good)
    page = (out / "report.html").read_text()
    assert "Errors (3 runs)" in page
    failed = error_runs(read_results(out), read_spec_doc(out))
    assert [r["run"] for r in failed] == [r["run"] for r in bad]
    assert [r["command"].split()[1] for r in failed] == ["sim", "sim", "tune-passive"]  # a tuning that failed
    for r in failed:  # each error row's command, as the report lists it, meets the same error
        assert html.escape(r["command"]) in page
        proc = subprocess.run([sys.executable, "-m", "absorber_ros", *shlex.split(r["command"])[1:]], cwd=ROOT,
                              capture_output=True, text=True, timeout=120)
        assert proc.returncode == 2 and "force law defined for v <= 4 m/s, got v = 5.000 m/s" in proc.stderr


def test_a_campaign_whose_every_run_fails_still_gets_its_report(tmp_path: Path,
                                                                 capsys: pytest.CaptureFixture[str]) -> None:
    """No cell has a value: the maps show the empty grid and the report lists the errors (it raised an
    IndexError from the colour scale's percentile)."""
    spec = write_spec(tmp_path, """\
        set: {control.step: 5.0e-4, disturbance.custom: "tests.campaign_laws:fails_above_4_mps"}
        axes: {impact.velocity: [5.0, 6.0], impact.mass: [4.0, 5.0]}
        strategies: [assumed_kinematics, passive]
        """)
    out = tmp_path / "out"
    assert cli.main(["sweep", str(spec), "--out", str(out), "--workers", "0", "--quiet"]) == 0
    rows = read_results(out).to_pylist()
    assert len(rows) == 8 and all(r["error"] for r in rows)
    html = (out / "report.html").read_text()
    assert "Errors (8 runs)" in html
    assert all((out / f"map_{m}_median.png").stat().st_size > 0
               for m in ("optimality_ratio", "max_displacement", "valve_total_variation"))
    capsys.readouterr()


@pytest.mark.parametrize("where", ["set", "axis"])
def test_a_force_law_that_cannot_load_is_refused_with_nothing_run(tmp_path: Path, where: str,
                                                                   capsys: pytest.CaptureFixture[str]) -> None:
    law = '"tests.campaign_laws:no_such_law"'
    body = (f"set: {{control.step: 5.0e-4, disturbance.custom: {law}}}\naxes: {{impact.mass: [4.0]}}\n"
            if where == "set" else
            COARSE + f"axes: {{disturbance.custom: ['tests.campaign_laws:fails_above_4_mps', {law}]}}\n")
    spec = write_spec(tmp_path, body + "strategies: [passive]\n")
    out = tmp_path / "out"
    assert cli.main(["sweep", str(spec), "--out", str(out), "--workers", "0", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "`disturbance.custom`: cannot load 'tests.campaign_laws:no_such_law'" in err, err
    assert not out.exists()


def test_a_full_disk_mid_sweep_exits_2_and_resume_completes_the_table(tmp_path: Path,
                                                                       capsys: pytest.CaptureFixture[str]) -> None:
    """The sweep's process may not write files above 60 KB (RLIMIT_FSIZE: writes then fail with EFBIG, as a
    full disk fails them with ENOSPC): a clear error, exit 2, the rows written so far kept; --resume, with room
    again, runs the rest and gives the uninterrupted sweep's table."""
    import resource

    spec = write_spec(tmp_path, COARSE + "axes: {impact.mass: {linspace: [3.0, 7.0, 120]}}\nstrategies: [passive]\n")
    whole = tmp_path / "whole"
    assert cli.main(["sweep", str(spec), "--out", str(whole), "--workers", "0", "--quiet", "--no-report"]) == 0
    out = tmp_path / "out"
    argv = [sys.executable, "-m", "absorber_ros", "sweep", str(spec), "--out", str(out), "--workers", "0",
            "--quiet", "--no-report"]

    def small_files() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (60_000, 60_000))

    proc = subprocess.run(argv, capture_output=True, text=True, cwd=ROOT, timeout=300, preexec_fn=small_files)
    assert proc.returncode == 2, proc.stderr
    assert f"`--out`: cannot write to {out / 'journal.jsonl'} (File too large); the runs written before are kept" \
        in proc.stderr
    assert "Traceback" not in proc.stderr
    kept = list(iter_journal(out))
    assert 0 < len(kept) < 120
    proc = subprocess.run([*argv, "--resume"], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert proc.returncode == 0, proc.stderr
    strip = [{k: v for k, v in r.items() if k not in TIMING} for r in read_results(out).to_pylist()]
    assert strip == [{k: v for k, v in r.items() if k not in TIMING} for r in read_results(whole).to_pylist()]
    capsys.readouterr()


def test_a_table_that_cannot_be_written_exits_2_with_every_run_in_the_journal(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    spec = write_spec(tmp_path, COARSE + "axes: {impact.mass: [4.0, 5.0]}\nstrategies: [passive]\n")
    out = tmp_path / "out"
    argv = ["sweep", str(spec), "--out", str(out), "--workers", "0", "--quiet", "--no-report"]
    assert cli.main(argv) == 0
    whole = read_results(out).to_pylist()
    (out / "results.parquet").unlink()
    (out / "results.parquet.tmp").mkdir()  # in the way of the table's write, as a read-only disk would be
    assert cli.main([*argv, "--resume"]) == 2
    err = capsys.readouterr().err
    assert f"`--out`: cannot write {out / 'results.parquet'}" in err and "every run is in the journal" in err, err
    (out / "results.parquet.tmp").rmdir()
    assert cli.main([*argv, "--resume"]) == 0
    got = read_results(out).to_pylist()
    assert [{k: v for k, v in r.items() if k not in TIMING} for r in got] == \
        [{k: v for k, v in r.items() if k not in TIMING} for r in whole]


def test_a_report_that_cannot_be_written_exits_2_naming_the_file(tmp_path: Path,
                                                                 capsys: pytest.CaptureFixture[str]) -> None:
    spec = write_spec(tmp_path, COARSE + "axes: {impact.mass: [4.0, 5.0]}\nstrategies: [passive]\n")
    out = tmp_path / "out"
    assert cli.main(["sweep", str(spec), "--out", str(out), "--workers", "0", "--quiet", "--no-report"]) == 0
    before = (out / "results.parquet").read_bytes()
    (out / "report.html").mkdir()  # in the way, as a read-only or full disk would be
    assert cli.main(["sweep-report", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"`DIR`: cannot write {out / 'report.html'}" in err and "the results are untouched" in err, err
    assert (out / "results.parquet").read_bytes() == before


def test_resume_into_a_directory_without_a_campaign_says_it_starts_one(tmp_path: Path,
                                                                        capsys: pytest.CaptureFixture[str]) -> None:
    spec = write_spec(tmp_path, COARSE + "axes: {impact.mass: [4.0]}\nstrategies: [passive]\n")
    out = tmp_path / "typo"
    assert cli.main(["sweep", str(spec), "--out", str(out), "--workers", "0", "--quiet", "--no-report",
                     "--resume"]) == 0
    assert f"{out} holds no campaign to resume: starting it there" in capsys.readouterr().err
    assert read_results(out).num_rows == 1


def test_out_holding_another_campaign_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    a = write_spec(tmp_path, COARSE + "axes: {impact.mass: [4.0]}\nstrategies: [passive]\n", "a.yaml")
    b = write_spec(tmp_path, COARSE + "axes: {impact.mass: [4.5]}\nstrategies: [passive]\n", "b.yaml")
    out = tmp_path / "out"
    assert cli.main(["sweep", str(a), "--out", str(out), "--workers", "0", "--quiet", "--no-report"]) == 0
    before = (out / "journal.jsonl").read_bytes()
    assert cli.main(["sweep", str(b), "--out", str(out), "--workers", "0", "--quiet"]) == 2
    assert "holds a different campaign" in capsys.readouterr().err
    assert cli.main(["sweep", str(a), "--out", str(out), "--workers", "0", "--quiet"]) == 2
    assert "pass --resume" in capsys.readouterr().err
    assert (out / "journal.jsonl").read_bytes() == before
    assert cli.main(["sweep", str(a), "--out", str(out), "--workers", "0", "--quiet", "--resume"]) == 0
    assert read_results(out).num_rows == 1


@pytest.mark.parametrize("damage", [b"garbage\x00\xff", b"name: [1\n", b"- 1\n"], ids=["binary", "yaml", "list"])
def test_a_damaged_campaign_yaml_is_named_and_nothing_is_overwritten(tmp_path: Path, damage: bytes,
                                                                     capsys: pytest.CaptureFixture[str]) -> None:
    """The directory's campaign.yaml damaged (by hand, by the disk): the report and a resume are refused naming
    the file and what to do, with no traceback, and neither the file nor the journal is touched."""
    spec = write_spec(tmp_path, COARSE + "axes: {impact.mass: [4.0]}\nstrategies: [passive]\n")
    out = tmp_path / "out"
    assert cli.main(["sweep", str(spec), "--out", str(out), "--workers", "0", "--quiet", "--no-report"]) == 0
    (out / "campaign.yaml").write_bytes(damage)
    before = (damage, (out / "journal.jsonl").read_bytes())
    capsys.readouterr()
    assert cli.main(["sweep-report", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"absorber sweep-report: error: `DIR`: {out / 'campaign.yaml'} ") and "restore it" in err
    assert cli.main(["sweep", str(spec), "--out", str(out), "--workers", "0", "--quiet", "--resume"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"absorber sweep: error: `--out`: {out / 'campaign.yaml'} ") and "Traceback" not in err
    assert "restore the file, or run into another directory" in err
    assert ((out / "campaign.yaml").read_bytes(), (out / "journal.jsonl").read_bytes()) == before


def test_a_damaged_results_parquet_is_rebuilt_from_the_journal(tmp_path: Path,
                                                                capsys: pytest.CaptureFixture[str]) -> None:
    spec = write_spec(tmp_path, COARSE + "axes: {impact.mass: [4.0, 5.0]}\nstrategies: [passive]\n")
    out = tmp_path / "out"
    assert cli.main(["sweep", str(spec), "--out", str(out), "--workers", "0", "--quiet", "--no-report"]) == 0
    whole = read_results(out).to_pylist()
    pq_file = out / "results.parquet"
    pq_file.write_bytes(pq_file.read_bytes()[: pq_file.stat().st_size // 2])  # truncated
    capsys.readouterr()
    assert read_results(out).to_pylist() == whole
    assert "is not a readable Parquet file" in capsys.readouterr().err
    (out / "journal.jsonl").unlink()
    with pytest.raises(CampaignError, match="no journal.jsonl to rebuild it from"):
        read_results(out)


@pytest.mark.parametrize("made_by", ["other source", "other version, before code identities"])
def test_resume_by_other_code_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str], made_by: str) -> None:
    spec = write_spec(tmp_path, COARSE + "axes: {impact.mass: [4.0, 5.0]}\nstrategies: [passive]\n")
    out = tmp_path / "out"
    argv = ["sweep", str(spec), "--out", str(out), "--workers", "0", "--quiet", "--no-report"]
    assert cli.main(argv) == 0
    meta = out / "campaign.yaml"
    doc = yaml.safe_load(meta.read_text())
    assert doc["code"] == code_identity() and doc["code"].startswith(doc["version"] + "+")
    if made_by == "other source":
        doc["code"] = doc["version"] + "+000000000000"
        expected = f"holds 2 results of absorber_ros {doc['code']}, this is {code_identity()}"
    else:  # a directory written before campaign.yaml held the code: its version decides
        del doc["code"]
        doc["version"] = "0.0.1"
        expected = "holds 2 results of absorber_ros 0.0.1, this is"
    meta.write_text(yaml.safe_dump(doc, sort_keys=False))
    before = (meta.read_bytes(), (out / "journal.jsonl").read_bytes())
    assert cli.main([*argv, "--resume"]) == 2
    assert expected in capsys.readouterr().err
    assert (meta.read_bytes(), (out / "journal.jsonl").read_bytes()) == before


def test_out_that_is_a_file_or_under_one_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    spec = write_spec(tmp_path, COARSE + "axes: {impact.mass: [4.0]}\nstrategies: [passive]\n")
    f = tmp_path / "afile"
    f.write_text("mine")
    assert cli.main(["sweep", str(spec), "--out", str(f), "--workers", "0", "--quiet"]) == 2
    assert "is a file, not a directory" in capsys.readouterr().err
    assert cli.main(["sweep", str(spec), "--out", str(f / "sub"), "--workers", "0", "--quiet"]) == 2
    assert f"cannot write the results directory {f / 'sub'}: Not a directory" in capsys.readouterr().err
    assert f.read_text() == "mine"


def test_a_damaged_journal_line_is_skipped_reported_and_run_again_on_resume(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    spec = write_spec(tmp_path, "name: damaged\nbase: default\n" + COARSE + "axes: {impact.mass: [3.0, 4.0, 5.0]}\n"
                      "strategies: [passive]\n")
    out = tmp_path / "out"
    argv = ["sweep", str(spec), "--out", str(out), "--workers", "0", "--quiet", "--no-report"]
    assert cli.main(argv) == 0
    whole = read_results(out).to_pylist()
    lines = (out / "journal.jsonl").read_text().splitlines(keepends=True)
    lines[1] = '{"run": 1, "hash": "3f2a' + "\x00" * 5 + '\n'  # a row cut and padded, as a disk error leaves it
    lines.insert(2, '["not", "a", "row"]\n')
    lines.insert(3, '{"hash": "zz", "run": "one", "strategy": "passive"}\n')  # JSON, but not a row's types
    (out / "journal.jsonl").write_text("".join(lines))
    (out / "results.parquet").unlink()
    capsys.readouterr()
    partial = read_results(out)
    err = capsys.readouterr().err
    assert partial.column("run").to_pylist() == [0, 2]
    assert "3 line(s) are not result rows and were skipped (line 2, 3, 4)" in err and "--resume runs" in err
    assert cli.main([*argv, "--resume"]) == 0
    table = read_results(out)
    assert table.column("run").to_pylist() == [0, 1, 2]
    for got, want in zip(table.to_pylist(), whole, strict=True):
        for k in want:
            if k not in TIMING:
                same_numbers(got[k], want[k], k)


def test_a_journal_row_with_a_value_of_another_type_is_named(tmp_path: Path) -> None:
    """A row whose summary value was edited into text (a row's types, else): the table cannot hold it beside the
    other rows' numbers; reading it names the run, the column and the value instead of an Arrow traceback."""
    spec = write_spec(tmp_path, COARSE + "axes: {impact.mass: [3.0, 4.0, 5.0]}\nstrategies: [passive]\n")
    out = tmp_path / "out"
    assert cli.main(["sweep", str(spec), "--out", str(out), "--workers", "0", "--quiet", "--no-report"]) == 0
    lines = (out / "journal.jsonl").read_text().splitlines()
    row = json.loads(lines[1])
    row["max_displacement"] = "ninety"
    lines[1] = json.dumps(row)
    (out / "journal.jsonl").write_text("\n".join(lines) + "\n")
    (out / "results.parquet").unlink()
    with pytest.raises(CampaignError, match=rf"the row of run {row['run']} \(hash {row['hash']}\) holds 'ninety' "
                                            r"in `max_displacement`, where the other rows hold a number"):
        read_results(out)


def test_journal_table_keeps_every_column_when_an_error_row_comes_first(tmp_path: Path) -> None:
    """The journal is in completion order: a run that raised can be its first line (it has no summary keys)."""
    from absorber_ros.campaign.store import journal_table

    rows = [{"run": 1, "hash": "a", "strategy": "x", "error": "ValueError: boom"},
            {"run": 0, "hash": "b", "strategy": "y", "optimality_ratio": 1.02, "peak_deceleration": 180.0,
             "error": None}]
    (tmp_path / "journal.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    got = journal_table(tmp_path).to_pylist()
    assert got[0] == {**rows[1], "error": None} and got[1]["optimality_ratio"] is None
    assert got[1]["error"] == "ValueError: boom"


def test_deadline_stops_a_python_loop_and_leaves_nothing_pending() -> None:
    from absorber_ros.campaign.worker import RunTimeout, deadline

    t0 = time.monotonic()
    with pytest.raises(RunTimeout), deadline(0.2):
        while True:
            pass
    assert 0.2 <= time.monotonic() - t0
    with deadline(0.2):  # a block that ends first is not interrupted, then or later
        pass
    time.sleep(0.4)
    with deadline(None):
        time.sleep(0.01)
    caught: list[BaseException] = []

    def task() -> None:  # as in a Dask worker: outside the main thread, where no signal can reach
        try:
            with deadline(0.2):
                while True:
                    pass
        except RunTimeout as exc:
            caught.append(exc)

    import threading

    t = threading.Thread(target=task)
    t.start()
    t.join(10)
    assert not t.is_alive() and len(caught) == 1


def test_a_run_that_hangs_becomes_a_timeout_row_and_the_campaign_goes_on(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A strategy stuck in a loop (a user's plugin, say): `timeout` stops that run, the others are whole."""
    from absorber_ros.control import register
    from absorber_ros.control.registry import unregister
    from absorber_ros.control.strategies import IPCController

    class Stuck(IPCController):
        name = "test_stuck"

        def correct(self, x: object, a_opt: float) -> tuple[tuple[float, ...], str, float]:
            while True:
                pass

    register("test_stuck", Stuck)
    try:
        spec = write_spec(tmp_path, "name: stuck\nbase: default\n" + COARSE
                          + "axes: {impact.mass: [3.0, 4.0]}\nstrategies: [test_stuck, passive]\ntimeout: 0.5\n")
        out = tmp_path / "out"
        assert cli.main(["sweep", str(spec), "--out", str(out), "--workers", "0", "--quiet", "--no-report"]) == 0
        rows = read_results(out).to_pylist()
        out_text = capsys.readouterr().out
        assert cli.main(["sweep", str(spec), "--out", str(tmp_path / "o2"), "--timeout", "nan", "--quiet"]) == 2
        assert "`--timeout`: a run's wall-time limit" in capsys.readouterr().err
        assert not (tmp_path / "o2").exists()
    finally:
        unregister("test_stuck")
    assert [r["strategy"] for r in rows] == ["test_stuck", "passive", "test_stuck", "passive"]
    for r in rows[0::2]:
        assert r["error"] == "RunTimeout: the run took longer than the campaign's timeout of 0.5 s (wall)"
        assert r["optimality_ratio"] is None and r["wall_s"] >= 0.5
    assert all(r["error"] is None and r["optimality_ratio"] > 1.0 for r in rows[1::2])
    assert "2 with errors" in out_text


@pytest.mark.parametrize("strategy", ["passive", "passive_tuned"])
def test_the_timeout_stops_a_run_inside_the_compiled_whole_run(tmp_path: Path, strategy: str) -> None:
    """The passive baselines integrate a run in compiled spans (`passive_run.whole_run`), not in one call the
    time limit cannot interrupt: with 10 000 sub-steps a step, one call overran a 2 s limit by 8 s."""
    from absorber_ros.passive_run import SPAN_SUBSTEPS

    assert SPAN_SUBSTEPS <= 4096
    spec = write_spec(tmp_path, f"set: {{control.substeps: 10000}}\naxes: {{impact.mass: [5.0]}}\n"
                                f"strategies: [{strategy}]\ntimeout: 0.5\n")
    (row,) = run_campaign(load_campaign(spec), tmp_path / "out", workers=0).to_pylist()
    assert row["error"] == "RunTimeout: the run took longer than the campaign's timeout of 0.5 s (wall)"
    assert 0.5 <= row["wall_s"] < 2.5, row["wall_s"]  # a span is ~2000 sub-steps: tens of ms at 32x refinement


def test_progress_prints_plain_lines_without_a_terminal() -> None:
    from absorber_ros.campaign.progress import Progress

    buf = io.StringIO()
    p = Progress(10, 2, stream=buf, every_s=0.0)
    p.update([{"optimality_ratio": 1.5, "error": None}, {"error": "ValueError: x"}])
    p.update([{"optimality_ratio": 1.2, "error": None}])
    p.close()
    lines = buf.getvalue().splitlines()
    assert len(lines) == 3 and lines[0].startswith("sweep: 4/10 runs (40.0 %)") and "runs/s, ETA" in lines[0]
    assert "5/10 runs" in lines[1] and "errors 1, worst ratio 1.5000" in lines[2]
    quiet = io.StringIO()
    q = Progress(10, 0, quiet=True, stream=quiet, every_s=0.0)
    q.update([{"optimality_ratio": 3.0}])
    q.close()
    assert quiet.getvalue() == "" and q.worst == 3.0 and q.done == 1


def test_batches_shrink_at_the_tail_in_whole_points_and_cover_every_run_once() -> None:
    runs = [(i, f"h{i}", {}, "s") for i in range(1000)]
    skip = {"h3", "h500"}
    guided = list(batches(iter(runs), 50, skip, 998, 10, 2))
    sizes = [len(b) for b in guided]
    assert [r for b in guided for r in b] == [r for r in runs if r[1] not in skip]
    assert sizes[:15] == [50] * 15 and sizes[-4:] == [10, 10, 10, 8]  # the last tasks: one point each
    assert sizes == sorted(sizes, reverse=True) and all(n % 10 == 0 for n in sizes[:-1])
    fixed = [len(b) for b in batches(iter(runs), 50, skip, 998)]  # no floor (the spec's `batch:`): as given
    assert fixed == [50] * 19 + [48]


def test_batch_size_keeps_every_worker_busy_and_the_spec_decides_first(tmp_path: Path) -> None:
    big = load_campaign(ROOT / "campaigns" / "robustness.yaml")
    assert big.batch_size(48, 2) == 50 and big.batch_size(1, 2) == 10  # whole points to the executor's floor
    small = tmp_path / "small.yaml"
    small.write_text("name: small\nbase: default\naxes: {impact.mass: [3.0, 4.0, 5.0, 6.0]}\n"
                     "strategies: [passive, two_stage]\n")
    assert load_campaign(small).batch_size(48, 2) == 1  # 8 runs: 4 tasks a worker would need 1 run a task
    small.write_text(small.read_text() + "batch: 5\n")
    assert load_campaign(small).batch_size(48, 2) == 5


class _Raised(Exception):
    pass


def test_signal_guard_defers_sigterm_and_ctrl_c_to_the_end_of_the_held_code():
    """The pool's bookkeeping runs `held`: a SIGTERM or Ctrl-C then (whose handlers raise) reaches its handler
    when the held code ends, not inside it, where it could leave a lock of the pool's threads held."""
    import signal

    from absorber_ros.campaign.guard import SignalGuard

    seen: list[int] = []

    def handler(signum: int, _frame: object) -> None:
        seen.append(signum)
        raise _Raised(signum)

    before = {s: signal.signal(s, handler) for s in SignalGuard.SIGNALS}
    try:
        for sig in SignalGuard.SIGNALS:
            guard = SignalGuard()
            guard.install()
            try:
                n0 = len(seen)
                with pytest.raises(_Raised):
                    with guard.held():
                        signal.raise_signal(sig)
                        with guard.held():  # nested: still held when the inner block ends
                            pass
                        assert len(seen) == n0  # recorded, not handled, inside the held code
                assert seen[n0:] == [sig]  # handled once, as the held code ended
                with pytest.raises(_Raised):  # not held: at once
                    signal.raise_signal(sig)
            finally:
                guard.uninstall()
            assert signal.getsignal(sig) is handler
    finally:
        for s, h in before.items():
            signal.signal(s, h)


def test_retry_errors_runs_the_error_rows_again_and_their_new_rows_replace_them(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    """Runs that failed for a cause that has gone (`--resume` alone keeps their error rows): `--retry-errors`
    runs only those again, and the table then has one row per run, the new one, as a sweep with no failure."""
    marker = tmp_path / "there"
    monkeypatch.setenv("ABSORBER_TEST_ONCE", str(marker))
    spec = write_spec(tmp_path, COARSE.replace("}", ', disturbance.custom: "tests.campaign_laws:'
                                                     'fails_above_4_mps_until_marked"}')
                      + "axes: {impact.velocity: [3.0, 4.5, 3.5, 5.0]}\nstrategies: [passive, constant_valve]\n")
    out, clean = tmp_path / "out", tmp_path / "clean"
    argv = ["sweep", str(spec), "--out", str(out), "--workers", "0", "--quiet", "--no-report"]
    assert cli.main(argv) == 0
    first = read_results(out).to_pylist()
    assert sorted(r["impact.velocity"] for r in first if r["error"]) == [4.5, 4.5, 5.0, 5.0]
    marker.touch()
    assert cli.main([*argv, "--resume"]) == 0
    assert read_results(out).to_pylist() == first
    journal = (out / "journal.jsonl").read_text().splitlines()
    assert cli.main([*argv, "--retry-errors"]) == 0
    assert len((out / "journal.jsonl").read_text().splitlines()) == len(journal) + 4
    assert cli.main(["sweep", str(spec), "--out", str(clean), "--workers", "0", "--quiet", "--no-report"]) == 0
    again = read_results(out)
    assert again.num_rows == 8 and not any(again.column("error").to_pylist())
    strip = [{k: v for k, v in r.items() if k not in TIMING} for r in again.to_pylist()]
    assert strip == [{k: v for k, v in r.items() if k not in TIMING} for r in read_results(clean).to_pylist()]
    assert [r["run"] for r in again.to_pylist()] == list(range(8))
    capsys.readouterr()
