"""`absorber compare`'s figures read for every strategy: a panel named after each, the command as lines (not a band
of per-step segments), one legend below the panels that covers none of them, time ticks under every column."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import scenario

from absorber_ros.analysis.compare_figures import _deceleration, _time_limit, _valve_opening
from absorber_ros.oracle import feasible_optimum
from absorber_ros.sim import simulate

NAMES = ("two_stage", "assumed_kinematics", "passive")
"""two_stage sweeps its command inside every step; an odd count leaves one slot empty."""


@pytest.fixture(scope="module")
def runs() -> dict:
    s = scenario("viscous")
    out = {}
    for n in NAMES:
        r = simulate(s, n)
        r.info.update(mass=s.impact.mass, stroke=s.rig.stroke)
        out[n] = r
    return {"runs": out, "oracle": feasible_optimum(s)}


def overlaps(a, b) -> bool:  # type: ignore[no-untyped-def]
    return a.x0 < b.x1 and b.x0 < a.x1 and a.y0 < b.y1 and b.y0 < a.y1


@pytest.mark.parametrize("draw", ["valve", "deceleration"])
def test_every_strategy_has_a_titled_panel_and_the_legend_covers_none(runs: dict, draw: str) -> None:
    import matplotlib.pyplot as plt

    t_lim = _time_limit(runs["runs"])
    fig = (_valve_opening(runs["runs"], t_lim, "") if draw == "valve"
           else _deceleration(runs["runs"], runs["oracle"], t_lim, ""))
    try:
        fig.canvas.draw()
        panels = [ax for ax in fig.axes if ax.get_visible()]
        assert [ax.get_title().split(" (")[0] for ax in panels] == list(NAMES)
        assert all(ax.get_legend() is None for ax in panels) and len(fig.legends) == 1
        box = fig.legends[0].get_window_extent()
        assert not any(overlaps(box, ax.get_window_extent()) for ax in panels)
        for ax in panels[-2:]:  # the bottom of each column, the panel above the empty slot included
            assert ax.get_xlabel() == "time from impact (ms)"
            assert any(t.get_text() for t in ax.get_xticklabels())
    finally:
        plt.close(fig)


def test_a_command_that_moves_inside_a_step_is_two_lines_not_a_band(runs: dict) -> None:
    import matplotlib.pyplot as plt

    fig = _valve_opening(runs["runs"], _time_limit(runs["runs"]), "")
    try:
        two_stage = fig.axes[0]
        lines = two_stage.get_lines()
        assert len(lines) == 3  # opening, command at the start and at the end of each step
        assert all(np.isfinite(np.asarray(line.get_ydata(), dtype=float)).all() for line in lines)
        assert len(fig.axes[2].get_lines()) == 2  # passive holds its command through every step
    finally:
        plt.close(fig)
