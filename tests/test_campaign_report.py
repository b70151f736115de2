"""The campaign report's figures say what they show: ratio bins that separate 1.001 / 1.01 / 1.03 / 1.1 next to a
poor baseline, units on axes and colour bars, feasible-only statistics, the worst runs of every strategy."""

from __future__ import annotations

import pytest

pa = pytest.importorskip("pyarrow")

from absorber_ros.campaign.report import (  # noqa: E402
    axis_label,
    heatmap_figure,
    key_unit,
    seeds_text,
    strategy_summary,
    worst_runs,
)

MASSES = [2.5, 5.0, 7.5, 10.0]
IPC = [1.0005, 1.005, 1.02, 1.06]
"""Four IPC cells a clipped linear scale (to 1.96 for the passive baseline) painted one colour."""


def ratio_table() -> object:
    rows = [{"strategy": "two_stage", "impact.mass": m, "impact.velocity": 5.0, "optimality_ratio": r,
             "feasible": True, "bottomed": False} for m, r in zip(MASSES, IPC, strict=True)]
    rows += [{"strategy": "passive", "impact.mass": m, "impact.velocity": 5.0, "optimality_ratio": 1.9 + 0.02 * i,
              "feasible": True, "bottomed": False} for i, m in enumerate(MASSES)]
    return pa.Table.from_pylist(rows)


def cell_colours(fig: object, panel: int) -> list[tuple[float, ...]]:
    im = fig.axes[panel].images[0]  # type: ignore[attr-defined]
    rgba = im.to_rgba(im.get_array())
    return [tuple(round(float(c), 4) for c in rgba[0, j]) for j in range(rgba.shape[1])]


def test_ipc_cells_near_one_get_distinct_colours_beside_a_poor_baseline() -> None:
    import matplotlib.pyplot as plt

    fig = heatmap_figure(ratio_table(), "optimality_ratio", "optimality ratio (–)", 1.0, "impact.mass",
                         "impact.velocity", MASSES, [5.0], ["passive", "two_stage"], "median", "{:.3f}")
    try:
        ipc = cell_colours(fig, 1)
        assert len(set(ipc)) == 4, ipc  # 1.0005, 1.005, 1.02 and 1.06 are four colours
        assert not set(ipc) & set(cell_colours(fig, 0))  # and none of them is a passive colour
        bar = fig.axes[-1]
        assert bar.get_ylabel() == "optimality ratio (–)"
        labels = [t.get_text() for t in bar.get_yticklabels()]
        assert {"1.001", "1.01", "1.03", "1.1"} <= set(labels), labels
        assert fig.axes[0].get_xlabel() == "impact.mass (kg)" and fig.axes[0].get_ylabel() == "impact.velocity (m/s)"
    finally:
        plt.close(fig)


def test_a_displacement_map_does_not_colour_hundredths_of_a_millimetre() -> None:
    import matplotlib.pyplot as plt

    table = pa.Table.from_pylist([{"strategy": "s", "impact.mass": m, "max_displacement": d, "feasible": True,
                                   "bottomed": False} for m, d in zip(MASSES, (0.08997, 0.08999, 0.09, 0.09001),
                                                                      strict=True)])
    fig = heatmap_figure(table, "max_displacement", "max displacement (mm)", 1e3, "impact.mass", None, MASSES, [],
                         ["s"], "median", "{:.1f}")
    try:
        colours = cell_colours(fig, 0)
        spread = max(max(c[k] for c in colours) - min(c[k] for c in colours) for k in range(3))
        assert spread < 0.05, colours  # 89.97-90.01 mm: one colour, not the whole scale
        assert fig.axes[-1].get_ylabel() == "max displacement (mm)"
        assert "on a colour scale of" in fig._suptitle.get_text()  # type: ignore[attr-defined]
    finally:
        plt.close(fig)
    spread_table = pa.Table.from_pylist([{"strategy": "s", "impact.mass": m, "max_displacement": d, "feasible": True,
                                          "bottomed": False} for m, d in zip(MASSES, (0.05, 0.06, 0.07, 0.09),
                                                                             strict=True)])
    fig = heatmap_figure(spread_table, "max_displacement", "max displacement (mm)", 1e3, "impact.mass", None,
                         MASSES, [], ["s"], "median", "{:.1f}")
    try:
        assert len(set(cell_colours(fig, 0))) == 4  # differences that matter keep their colours
    finally:
        plt.close(fig)


def test_statistics_pool_feasible_runs_and_count_the_others_apart() -> None:
    rows = [{"strategy": "s", "optimality_ratio": r, "feasible": f, "bottomed": False, "max_displacement": 0.09,
             "valve_total_variation": 1e-5} for r, f in ((1.01, True), (1.02, True), (1.5, False))]
    table = pa.Table.from_pylist(rows)
    (row,) = strategy_summary(table, ["s"])
    assert row["runs"] == 3 and row["infeasible"] == 1
    assert row["optimality_ratio.max"] == 1.02 and row["optimality_ratio.median"] == pytest.approx(1.015)
    (every,) = strategy_summary(table, ["s"], feasible_only=False)
    assert every["optimality_ratio.max"] == 1.5


def test_worst_runs_are_listed_per_strategy() -> None:
    rows = [{"run": i, "strategy": st, "impact.mass": 5.0, "optimality_ratio": r, "feasible": f, "bottomed": False}
            for i, (st, r, f) in enumerate([("passive", 2.0 + k / 10, True) for k in range(30)]
                                           + [("two_stage", (1001 + k) / 1000, True) for k in range(8)]
                                           + [("two_stage", 9.0, False)])]
    doc = {"campaign": {"base": "default", "axes": {"impact.mass": [5.0]}, "strategies": ["passive", "two_stage"],
                        "seeds": None}}
    worst = worst_runs(pa.Table.from_pylist(rows), doc, n=3)
    assert sorted(worst) == ["passive", "two_stage"]
    assert [r["optimality_ratio"] for r in worst["two_stage"]] == [1.008, 1.007, 1.006]  # the infeasible 9.0 is not
    assert len(worst["passive"]) == 3
    assert worst["two_stage"][0]["command"].startswith("absorber sim --scenario default --set impact.mass=5.0")


def test_units_and_seeds_read_as_text() -> None:
    assert key_unit("impact.mass") == "kg" and key_unit("disturbance.damping") == "N s/m"
    assert key_unit("controller.actuator.time_constant") == "s" and key_unit("no.such") == ""
    assert axis_label("rig.stroke") == "rig.stroke (m)" and axis_label("controller.strategy") == "controller.strategy"
    assert seeds_text(None).startswith("none") and "None" not in seeds_text(None)
    assert seeds_text(list(range(100))) == "0–99 (100 seeds)" and seeds_text([3, 11]) == "3, 11"


@pytest.mark.parametrize(("columns", "annotated"), [(4, True), (9, True), (16, False)])
def test_cell_values_are_written_only_where_they_fit(columns: int, annotated: bool) -> None:
    """A value's text fits its cell (smaller on narrow cells), and none is written where it cannot fit; long
    tick labels (0.000158) are turned so that they do not run into each other."""
    import matplotlib.pyplot as plt

    xs = [5e-5 * 1.8 ** k for k in range(columns)]
    table = pa.Table.from_pylist([{"strategy": "s", "valve.actuator.time_constant": x, "optimality_ratio": 1.0123,
                                   "feasible": True, "bottomed": False} for x in xs])
    fig = heatmap_figure(table, "optimality_ratio", "ratio", 1.0, "valve.actuator.time_constant", None, xs, [], ["s"],
                         "median", "{:.3f}")
    try:
        fig.canvas.draw()
        texts = fig.axes[0].texts
        assert bool(texts) is annotated
        renderer = fig.canvas.get_renderer()  # type: ignore[attr-defined]
        boxes = [t.get_window_extent(renderer) for t in texts]
        assert all(a.x1 <= b.x0 for a, b in zip(boxes, boxes[1:], strict=False))  # no two values overlap
        assert fig.axes[0].get_xlabel() == "valve.actuator.time_constant (s)"
        assert fig.axes[0].get_xticklabels()[0].get_rotation() == 30
    finally:
        plt.close(fig)
