"""The HTML pages `absorber analyze --out` and `absorber sweep-report` write, opened in a real browser (Debian's
headless Chromium driven by Playwright): every image loads, the console stays clean, nothing overflows 1280 px.

Needs /usr/bin/chromium (`apt-get install chromium`; .ci/run installs it) and the `playwright` package (the
`browser` extra); without either the tests skip, naming what is missing.
"""

from __future__ import annotations

import shutil
import textwrap
from pathlib import Path

import pytest
from conftest import scenario
from test_recording_support import write_sim_recording

from absorber_ros import cli

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
WIDTH = 1280
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]
"""As the machine notes say: without the background-networking flags Chromium's calls home are refused by the
closed network, many at a time, and show up as console errors."""

PAGE_CHECK = """() => {
  const imgs = [...document.images].map(i => ({src: i.getAttribute('src'), complete: i.complete,
                                                 w: i.naturalWidth, h: i.naturalHeight}));
  const vw = document.documentElement.clientWidth;
  const wide = [];
  for (const el of document.body.querySelectorAll('*')) {
    const r = el.getBoundingClientRect();
    if (r.width > 0 && r.right > vw + 1) {
      let p = el.parentElement, scrolled = false;   // inside a box that scrolls sideways itself: fine
      while (p && p !== document.body) {
        const ox = getComputedStyle(p).overflowX;
        if ((ox === 'auto' || ox === 'scroll' || ox === 'hidden') && p.getBoundingClientRect().right <= vw + 1) {
          scrolled = true; break;
        }
        p = p.parentElement;
      }
      if (!scrolled) wide.push(el.tagName + (el.className ? '.' + el.className : '') + ' right=' + Math.round(r.right));
    }
  }
  return {imgs, scrollWidth: document.documentElement.scrollWidth, vw, wide: wide.slice(0, 10),
          title: document.title};
}"""


@pytest.fixture(scope="module")
def browser():
    if not Path(CHROMIUM).exists():
        pytest.skip(f"no Chromium browser at {CHROMIUM}: apt-get install chromium (.ci/run does)")
    sync_api = pytest.importorskip("playwright.sync_api",
                                   reason="the Playwright driver for Chromium is missing: pip install playwright "
                                   "(the `browser` extra)")
    with sync_api.sync_playwright() as pw:  # launch() gives Chromium a fresh, empty profile of its own each time
        b = pw.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        yield b
        b.close()


def check_page(browser, page_path: Path) -> dict:  # type: ignore[no-untyped-def]
    """Open `page_path` at 1280 px; assert its images loaded, no console error, no failed request, no overflow."""
    assert page_path.is_file(), page_path
    page = browser.new_page(viewport={"width": WIDTH, "height": 900})
    problems: list[str] = []
    page.on("console", lambda m: problems.append(f"console {m.type}: {m.text}") if m.type == "error" else None)
    page.on("pageerror", lambda e: problems.append(f"page error: {e}"))
    page.on("requestfailed", lambda r: problems.append(f"request failed: {r.url} ({r.failure})"))
    page.goto(page_path.resolve().as_uri(), wait_until="load")
    page.wait_for_load_state("networkidle")
    got = page.evaluate(PAGE_CHECK)
    page.close()
    assert not problems, problems
    assert got["imgs"], f"{page_path.name}: no image at all"
    broken = [i["src"] for i in got["imgs"] if not (i["complete"] and i["w"] > 0 and i["h"] > 0)]
    assert not broken, f"{page_path.name}: images that did not load: {broken}"
    assert got["scrollWidth"] <= got["vw"] and not got["wide"], (
        f"{page_path.name} overflows {WIDTH} px: scrollWidth {got['scrollWidth']} > {got['vw']}; {got['wide']}")
    return got


def test_analyze_report_page_in_chromium(browser, tmp_path):
    mcap = tmp_path / "run.mcap"
    write_sim_recording(mcap, scenario(), "assumed_kinematics")
    out = tmp_path / "report"
    assert cli.main(["analyze", str(mcap), "--out", str(out)]) == 0
    got = check_page(browser, out / "report.html")
    assert len(got["imgs"]) == len(list(out.glob("*.png")))  # every figure written is on the page


SPEC = """\
name: browser
description: "2 x 2 grid, two strategies: a small campaign for the report page"
base: default
axes:
  impact.mass: [3.0, 4.0]
  impact.velocity: [4.0, 5.0]
strategies: [passive, assumed_kinematics]
"""


def test_sweep_report_page_in_chromium(browser, tmp_path):
    spec = tmp_path / "browser.yaml"
    spec.write_text(textwrap.dedent(SPEC))
    out = tmp_path / "sweep"
    assert cli.main(["sweep", str(spec), "--out", str(out), "--quiet", "--workers", "1", "--no-report"]) == 0
    assert cli.main(["sweep-report", str(out)]) == 0
    check_page(browser, out / "report.html")


PNG_1PX = "iVBORw0KGgoAAAANSUhEUgAAAAEAAAABCAQAAAC1HAwCAAAAC0lEQVR42mNkYAAAAAYAAjCB0C8AAAAASUVORK5CYII="


def test_check_page_catches_a_broken_image_and_an_overflow(browser, tmp_path):
    """The check itself can fail: a missing image, a console error and a 2000 px table are all reported."""
    page = tmp_path / "bad.html"
    page.write_text('<html><body><img src="missing.png"><table style="width:2000px"><tr><td>x</td></tr></table>'
                    '<script>console.error("boom")</script></body></html>')
    with pytest.raises(AssertionError) as e:
        check_page(browser, page)
    assert "boom" in str(e.value) or "missing.png" in str(e.value)
    page.write_text(f'<html><body><img src="data:image/png;base64,{PNG_1PX}">'
                    '<div style="width:2000px">wide</div></body></html>')
    with pytest.raises(AssertionError, match="overflows 1280 px"):
        check_page(browser, page)
