"""Golden runs: the default scenario with its own strategy and with `two_stage`, summary and trace; and the
matrix: every model-based strategy of the registry on ideal, noisy and realistic sensors, summary and a sparse trace.

``python tests/golden/regen.py`` rewrites ``tests/golden/<scenario>__<strategy>.json`` and
``.csv`` from this checkout; commit the diff when a change to the numbers is intended (and say
why in the commit message). ``tests/test_golden.py`` compares a fresh run with them to 1e-9.
Wall-clock fields (controller time per step, the package version) are left out.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))  # this checkout, not an installed copy

from absorber_ros.scenario_file import load_scenario  # noqa: E402
from absorber_ros.sim import simulate  # noqa: E402

SCENARIO = "default"
EXTRA_STRATEGIES = ("two_stage",)
WALL_CLOCK = frozenset({"controller_step_us", "version", "compute_us"})
"""Summary keys and trace columns that depend on the machine, not on the numbers."""
TRACE_COLUMNS = ("t", "u", "v", "a", "p1", "p2", "T1", "T2", "Av", "F_abs", "F_ext", "s_p1", "s_p2", "s_a", "s_u",
                 "a_opt", "ctrl_a_opt", "ctrl_dF", "ctrl_stage", "cmd_start", "cmd_end")
"""A subset of the trace columns: truth, the controller's inputs and its outputs."""
EVERY = 2
"""Every EVERY-th row (and always the last) is kept, so the files stay small (~65 kB each)."""


def strategies() -> tuple[str, ...]:
    """The scenario's own strategy first, then the extras."""
    own = load_scenario(SCENARIO).controller.strategy
    return (own, *(s for s in EXTRA_STRATEGIES if s != own))


def as_plain(obj: Any) -> Any:
    """A summary (mapping or dataclass, possibly nested) as plain dicts/lists/scalars."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: as_plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, Mapping):
        return {str(k): as_plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [as_plain(v) for v in obj]
    if hasattr(obj, "item") and callable(obj.item):  # NumPy scalars
        return obj.item()
    return obj


def flatten(d: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested summary -> {"a.b": value}, wall-clock keys (at any depth) dropped."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        if k in WALL_CLOCK:
            continue
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out |= flatten(v, key + ".")
        else:
            out[key] = v
    return out


def capture(strategy: str) -> tuple[dict[str, Any], dict[str, list[float]]]:
    """One run's comparable summary and trace columns."""
    res = simulate(load_scenario(SCENARIO), strategy)
    summary = flatten(as_plain(res.metrics))
    trace = res.trace
    n = trace.t_rel.size
    rows = sorted({*range(0, n, EVERY), n - 1})
    cols = {c: [float(x) for x in (trace.t_rel if c == "t" else trace[c])[rows]] for c in TRACE_COLUMNS}
    return summary, cols


def stem(strategy: str) -> str:
    return f"{SCENARIO}__{strategy}"


def _json_value(v: Any) -> Any:
    return None if isinstance(v, float) and not math.isfinite(v) else v


def write(strategy: str, directory: Path = HERE) -> list[Path]:
    summary, cols = capture(strategy)
    js = directory / f"{stem(strategy)}.json"
    js.write_text(json.dumps({k: _json_value(v) for k, v in sorted(summary.items())}, indent=1) + "\n")
    tr = directory / f"{stem(strategy)}.csv"
    with open(tr, "w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(TRACE_COLUMNS)
        for row in zip(*(cols[c] for c in TRACE_COLUMNS), strict=True):
            w.writerow([repr(x) for x in row])
    return [js, tr]


def read_summary(strategy: str, directory: Path = HERE) -> dict[str, Any]:
    return json.loads((directory / f"{stem(strategy)}.json").read_text())


def read_trace(strategy: str, directory: Path = HERE) -> dict[str, list[float]]:
    with open(directory / f"{stem(strategy)}.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    head, body = rows[0], rows[1:]
    return {c: [float(r[i]) for r in body] for i, c in enumerate(head)}


MATRIX_SCENARIOS = ("default", "noisy", "realistic")
"""Ideal sensors (the one-call step and the spans), noise (the observer), latency and a lagging actuator."""
MATRIX_COLUMNS = ("t", "u", "a", "p1", "p2", "ctrl_a_opt", "ctrl_stage", "cmd_start", "cmd_end")
MATRIX_EVERY = 16
MATRIX = HERE / "matrix"


def matrix_strategies() -> tuple[str, ...]:
    """Every registered strategy but the passive valve and the reference ones (the NMPC needs an extra)."""
    from absorber_ros.control import controller_names

    skip = {"passive", *controller_names("reference")}
    return tuple(n for n in controller_names() if n not in skip)


def matrix_capture(scenario: str, strategy: str) -> dict[str, Any]:
    """One matrix run's comparable summary and every MATRIX_EVERY-th trace row (and the last) of MATRIX_COLUMNS."""
    res = simulate(load_scenario(scenario), strategy)
    trace = res.trace
    n = trace.t_rel.size
    rows = sorted({*range(0, n, MATRIX_EVERY), n - 1})
    cols = {c: [_json_value(float(x)) for x in (trace.t_rel if c == "t" else trace[c])[rows]] for c in MATRIX_COLUMNS}
    summary = {k: _json_value(v) for k, v in sorted(flatten(as_plain(res.metrics)).items())}
    return {"summary": summary, "trace": cols}


def matrix_path(scenario: str, strategy: str, directory: Path = MATRIX) -> Path:
    return directory / f"{scenario}__{strategy}.json"


def main() -> int:
    import absorber_ros

    print(f"absorber_ros from {Path(absorber_ros.__file__).parent}")
    for s in strategies():
        for p in write(s):
            print(f"wrote {p.relative_to(ROOT)} ({p.stat().st_size} bytes)")
    MATRIX.mkdir(exist_ok=True)
    for scen in MATRIX_SCENARIOS:
        for s in matrix_strategies():
            p = matrix_path(scen, s)
            p.write_text(json.dumps(matrix_capture(scen, s), indent=0) + "\n")
            print(f"wrote {p.relative_to(ROOT)} ({p.stat().st_size} bytes)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
