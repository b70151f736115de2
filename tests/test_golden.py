"""Golden runs: a fresh in-process run of the default scenario equals the committed one to 1e-9.

Any change to the numbers is a visible decision: rerun ``python tests/golden/regen.py``, look at
the diff of ``tests/golden/``, and commit it with the reason. Summary keys are matched by their
leaf name, so regrouping the summary does not count as a change; a key that appears or vanishes
does.
"""

from __future__ import annotations

import importlib.util
import json
import math
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
import pytest

GOLDEN = Path(__file__).resolve().parent / "golden"
RTOL = 1e-9
ATOL_OF_COLUMN = 1e-12
"""Trace entries near zero are compared to 1e-12 of the column's largest magnitude instead."""
REGEN = "rerun `python tests/golden/regen.py` and commit tests/golden/ if this change is intended"


def _load_regen() -> ModuleType:
    spec = importlib.util.spec_from_file_location("golden_regen", GOLDEN / "regen.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


regen = _load_regen()


def by_leaf(summary: dict[str, Any]) -> dict[str, Any]:
    leaves: dict[str, Any] = {}
    for k, v in summary.items():
        leaf = k.rsplit(".", 1)[-1]
        assert leaf not in leaves, f"summary key {leaf!r} appears twice ({k})"
        leaves[leaf] = v
    return leaves


def same(a: Any, b: Any) -> bool:
    """Golden value `a` (JSON) vs fresh `b`: numbers to RTOL, None == NaN, everything else exactly."""
    nan_b = isinstance(b, float) and math.isnan(b)
    if a is None or nan_b:
        return (a is None) and (b is None or nan_b)
    if isinstance(a, bool) or isinstance(b, bool) or isinstance(a, str) or isinstance(b, str):
        return a == b and type(a) is type(b)
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        if isinstance(a, int) and isinstance(b, int):
            return a == b
        return math.isclose(a, b, rel_tol=RTOL, abs_tol=0.0)
    return a == b


Fresh = tuple[str, dict[str, Any], dict[str, list[float]]]
"""strategy, summary, trace columns of a run made now"""


@pytest.fixture(scope="module", params=regen.strategies())
def fresh(request: pytest.FixtureRequest) -> Fresh:
    summary, trace = regen.capture(request.param)
    return request.param, summary, trace


def test_golden_files_are_small_and_cover_both_strategies() -> None:
    names = regen.strategies()
    assert len(names) == 2 and "two_stage" in names
    for s in names:
        for ext in ("json", "csv"):
            p = GOLDEN / f"{regen.stem(s)}.{ext}"
            assert p.is_file(), f"{p} missing: {REGEN}"
            assert p.stat().st_size < 100_000


def test_summary_matches_golden(fresh: Fresh) -> None:
    strategy, summary, _ = fresh
    want = by_leaf(regen.read_summary(strategy))
    have = by_leaf(summary)
    assert not regen.WALL_CLOCK & set(want), "wall-clock fields must not be in the golden summary"
    assert set(have) == set(want), (f"summary keys changed: new {sorted(set(have) - set(want))}, "
                                    f"gone {sorted(set(want) - set(have))}; {REGEN}")
    diff = {k: (want[k], have[k]) for k in want if not same(want[k], have[k])}
    assert not diff, f"{strategy}: summary differs from golden (golden, now): {diff}; {REGEN}"


def test_trace_matches_golden(fresh: Fresh) -> None:
    strategy, _, trace = fresh
    want = regen.read_trace(strategy)
    assert list(want) == list(regen.TRACE_COLUMNS), REGEN
    n_want, n_have = len(want["t"]), len(trace["t"])
    assert n_have == n_want, f"{strategy}: {n_have} trace rows kept, golden has {n_want}; {REGEN}"
    bad = []
    for c in regen.TRACE_COLUMNS:
        w, h = np.array(want[c]), np.array(trace[c])
        if not np.array_equal(np.isnan(w), np.isnan(h)):
            bad.append(f"{c}: NaN at other rows")
            continue
        ok = ~np.isnan(w)
        scale = np.max(np.abs(w[ok])) if ok.any() else 0.0
        close = np.isclose(h[ok], w[ok], rtol=RTOL, atol=ATOL_OF_COLUMN * scale)
        if not close.all():
            i = int(np.nonzero(~close)[0][0])
            bad.append(f"{c}: {np.count_nonzero(~close)} rows differ, first at t = {np.array(want['t'])[ok][i]:.6g} "
                       f"(golden {w[ok][i]!r}, now {h[ok][i]!r})")
    assert not bad, f"{strategy}: trace differs from golden:\n" + "\n".join(bad) + f"\n{REGEN}"


def test_comparison_is_sensitive() -> None:
    """The comparison above can fail: a change in the 9th digit of a metric or trace value is caught."""
    assert not same(175.77975002751808, 175.77975002751808 * (1 + 3e-9))
    assert same(175.77975002751808, 175.77975002751808 * (1 + 3e-10))
    assert not same(None, 0.0) and same(None, math.nan) and not same(0, False) and not same(3, 4)
    w = np.array(regen.read_trace(regen.strategies()[-1])["a"])
    h = w * (1 + 3e-9)
    assert not np.isclose(h, w, rtol=RTOL, atol=ATOL_OF_COLUMN * np.nanmax(np.abs(w))).all()


MATRIX = [(scen, s) for scen in regen.MATRIX_SCENARIOS for s in regen.matrix_strategies()]


def test_the_matrix_covers_every_model_based_strategy_on_each_sensor_case() -> None:
    files = {p.name for p in regen.MATRIX.glob("*.json")}
    assert {regen.matrix_path(scen, s).name for scen, s in MATRIX} == files, REGEN
    assert len(regen.matrix_strategies()) >= 8 and sum(p.stat().st_size for p in regen.MATRIX.glob("*.json")) < 400_000


@pytest.mark.parametrize("scen,strategy", MATRIX)
def test_matrix_run_matches_golden(scen: str, strategy: str) -> None:
    """Every model-based strategy on ideal, noisy and realistic sensors: the summary and a sparse trace (every
    `MATRIX_EVERY`-th row) equal the committed run to 1e-9."""
    want = json.loads(regen.matrix_path(scen, strategy).read_text())
    have = regen.matrix_capture(scen, strategy)
    ws, hs = by_leaf(want["summary"]), by_leaf(have["summary"])
    assert set(ws) == set(hs), f"summary keys changed: {sorted(set(ws) ^ set(hs))}; {REGEN}"
    diff = {k: (ws[k], hs[k]) for k in ws if not same(ws[k], hs[k])}
    assert not diff, f"{scen}/{strategy}: summary differs from golden (golden, now): {diff}; {REGEN}"
    for c in regen.MATRIX_COLUMNS:
        w = np.array([math.nan if v is None else v for v in want["trace"][c]])
        h = np.array([math.nan if v is None else v for v in have["trace"][c]])
        assert w.shape == h.shape, f"{scen}/{strategy}: {h.size} rows kept, golden has {w.size}; {REGEN}"
        assert np.array_equal(np.isnan(w), np.isnan(h)), f"{scen}/{strategy}: {c} NaN at other rows; {REGEN}"
        ok = ~np.isnan(w)
        scale = np.max(np.abs(w[ok])) if ok.any() else 0.0
        close = np.isclose(h[ok], w[ok], rtol=RTOL, atol=ATOL_OF_COLUMN * scale)
        assert close.all(), f"{scen}/{strategy}: {c} differs at {np.count_nonzero(~close)} rows; {REGEN}"
