"""The per-step time series of one run (`Trace`) and its column names, shared by every path."""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

TRUTH_COLUMNS = ("t", "u", "v", "a", "p1", "p2", "T1", "T2", "m1", "m2", "Av", "F_pneu", "F_dist", "F_ext",
                 "F_abs")
SAMPLE_COLUMNS = ("s_p1", "s_p2", "s_T1", "s_T2", "s_a", "s_u")
CONTROL_COLUMNS = ("ctrl_a_opt", "ctrl_dF", "ctrl_a_pred", "ctrl_stage", "cmd_start", "cmd_end", "compute_us")
ROW_COLUMNS = TRUTH_COLUMNS + SAMPLE_COLUMNS + CONTROL_COLUMNS
"""One step's row of the trace, the one layout every writer files (`impact_run.TraceStore` and the compiled spans'
`physics._kernel.row_k`, whose record `ROW` is generated from this list): the truth at the step's start, the
sample the controller was given, the controller's signals and the command it applied."""
CSV_FIRST = ("t", "u", "v", "a", "p1", "p2", "T1", "T2", "Av", "F_abs", "a_opt")
"""The CSV's leading columns; the rest follow in their `columns` order."""


@dataclass
class Trace:
    """Per-step time series of one run (columns as NumPy arrays; ``t`` from the run's start)."""

    columns: dict[str, np.ndarray]
    impact_time: float
    dt: float
    bottomed: bool

    def __getitem__(self, key: str) -> np.ndarray:
        return self.columns[key]

    @property
    def t_rel(self) -> np.ndarray:
        return self.columns["t"] - self.impact_time

    def write_csv(self, path: str | Path) -> None:
        """t (from the impact), u, v, a, p1, p2, T1, T2, Av, F_abs, a_opt, then the rest; SI units.

        Written to a sibling temporary file and renamed, so a reader never sees half a trace."""
        cols = list(CSV_FIRST) + [c for c in self.columns if c not in CSV_FIRST]
        data = dict(self.columns)
        data["t"] = self.t_rel
        path = Path(path)
        tmp = path.with_name(path.name + ".part")
        try:
            with open(tmp, "w", newline="") as fh:
                w = csv.writer(fh)
                w.writerow(cols)
                arrs = [data[c] for c in cols]
                for i in range(len(data["t"])):
                    w.writerow([f"{a[i]:.10g}" for a in arrs])
            tmp.replace(path)
        except BaseException:  # a full disk, a signal: no half trace left behind (its room goes back to the disk)
            tmp.unlink(missing_ok=True)
            raise
