"""Every number in the docs comes from a file a command writes: the rendered tables match benchmarks/results/, the
reference pages match the code, and no measured figure stands in the README or the guide outside a rendered block
(or a shell block, whose output the doc test checks)."""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path
from types import ModuleType

import pytest

ROOT = Path(__file__).resolve().parent.parent


def module(path: str) -> ModuleType:
    spec = importlib.util.spec_from_file_location(Path(path).stem + "_under_test", ROOT / path)
    assert spec is not None and spec.loader is not None
    m = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(m)
    return m


render = module("benchmarks/render.py")
generate = module("docs/generate.py")

MEASURED = re.compile(
    r"\b\d[\d  ,.]*\s?(?:µs|us|ns|MB|kB|runs/s|steps/s|msgs/s|k msgs/s)\b"  # times per step, memory, rates
    r"|\b\d+(?:\.\d+)?×(?!\s*\d)"  # speed-ups (not "3 × 3")
    r"|\b[01]\.\d{3,}\b"  # optimality ratios and the like, 1.0034
    r"|\b\d+(?:\.\d+)? s on \d+ workers?\b"  # campaign walls
)
"""What a measured figure looks like in prose; inputs (0.5 ms lag, 5 kg, 20 mm²) are not caught."""
FENCE = re.compile(r"^(```|~~~).*?^\1", re.S | re.M)
GENERATED = ("docs/reference/",)
"""Pages generated from the code (their ranges and defaults are the code's, not measurements)."""


def prose(text: str) -> str:
    """`text` without its rendered blocks, fenced blocks, HTML comments and inline code."""
    text = render.BLOCK.sub("", text)
    text = FENCE.sub("", text)
    text = re.sub(r"<!--.*?-->", "", text, flags=re.S)
    return re.sub(r"`[^`\n]*`", "", text)


def doc_files() -> list[Path]:
    return [p for p in render.DOCS if not str(p.relative_to(ROOT)).startswith(GENERATED)]


def test_rendered_blocks_are_up_to_date_with_their_result_files() -> None:
    assert render.check() == []


def test_every_block_names_a_source_and_its_date() -> None:
    blocks = [m for p in render.DOCS for m in render.BLOCK.finditer(p.read_text())]
    assert {m.group("name") for m in blocks} >= {"bench-table", "campaign-robustness", "campaign-actuator",
                                                 "campaign-noise_montecarlo", "strategies", "scenarios"}
    for name in ("bench-table", "campaign-actuator"):
        body = render.BLOCKS[name]()
        assert "`benchmarks/bench_" in body.replace("python benchmarks/", "`benchmarks/") or ".json`" in body
        assert re.search(r"20\d\d-\d\d-\d\d", body), name


def test_a_figure_edited_by_hand_or_without_a_source_fails() -> None:
    good = "<!-- render:campaign-actuator -->\n" + render.BLOCKS["campaign-actuator"]() + "\n<!-- render:end -->\n"
    assert render.render_text(good)[0] == good
    edited = good.replace("| assumed_kinematics | 54 |", "| assumed_kinematics | 55 |")
    assert edited != good and render.render_text(edited)[0] == good  # the file's figure comes back
    _, problems = render.render_text("<!-- render:no-such-table -->\n| 1.0001 |\n<!-- render:end -->\n", "X.md")
    assert problems and "no-such-table" in problems[0] and "has no source" in problems[0]


def test_the_actuator_claim_is_the_measured_one() -> None:
    """The README once said a 0.5 ms dead time bottoms every lag of 0.3 ms or more: assumed_kinematics never
    bottoms in that campaign. The guide's table is rendered from the campaign's own result."""
    c = render.load("shipped_campaigns")["campaigns"]["actuator"]
    ak = next(r for r in c["strategies"] if r["strategy"] == "assumed_kinematics")
    assert ak["bottomed"] == 0 and ak["runs"] == 54
    page = (ROOT / "docs" / "campaigns.md").read_text()
    assert render.campaign_table("actuator") in page


@pytest.mark.parametrize("path", doc_files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_no_measured_figure_outside_a_rendered_block(path: Path) -> None:
    found = [m.group(0) for m in MEASURED.finditer(prose(path.read_text()))]
    assert not found, (f"{path.relative_to(ROOT)} quotes figures no command renders: {found[:12]}; put them in a "
                       "`<!-- render:NAME -->` block (benchmarks/render.py) or a shell block whose output the doc "
                       "test checks, or drop them")


def test_the_scanner_catches_a_typed_figure() -> None:
    typed = ("The controller takes 7.8 µs a step and reaches 1.0034; the campaign ran in 57 s on 2 workers, "
             "12.0× faster.")
    assert len(MEASURED.findall(prose(typed))) == 4
    assert MEASURED.findall(prose("A valve lag of 0.5 ms and 5 kg at 5 m/s into a 90 mm stroke.")) == []


def test_reference_pages_and_figures_are_generated_from_the_code() -> None:
    assert generate.check() == []
