"""Every shell and Python block of the README and the guide runs as written.

Each page's ```bash / ```python blocks run in order in one temporary folder (holding the checkout's `scenarios/`,
`campaigns/` and `examples/`, as a clone has them), with `.venv/bin` first on PATH (what `. .venv/bin/activate`
does), a ROS domain of the tests' own and localhost discovery. `pip install` goes into the test's folder
(`PIP_TARGET`, on `PYTHONPATH`), never into the environment. HTML comments right above a block say more:

    <!-- doctest: skip: REASON -->   not run here, for the stated reason
    <!-- doctest: slow -->           run only with `-m slow` (long runs: campaigns, ROS, benchmarks)
    <!-- doctest: expect: TEXT -->   its output (stdout and stderr) holds TEXT (repeatable)
    <!-- doctest: exit: N -->        it exits N (default 0)

Blocks in other languages (```text, ```yaml, ```toml), and blocks that only include a file of the checkout
(`--8<-- "examples/..."`), are shown, not run.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PAGES = [ROOT / "README.md", *sorted(p for p in (ROOT / "docs").glob("*.md"))]
"""The README and the guide's pages (the generated reference pages hold no commands to run)."""
RUN = {"bash": "bash", "sh": "bash", "shell": "bash", "console": "bash", "python": "python"}
FENCE = re.compile(r"^```(?P<lang>[\w-]*)[^\n]*\n(?P<body>.*?)^```[ \t]*$", re.S | re.M)
DIRECTIVE = re.compile(r"<!--\s*doctest:\s*(?P<key>skip|slow|expect|exit)\s*(?::\s*(?P<value>.*?))?\s*-->")
SNIPPET = re.compile(r'--8<-- "[^"]+"')
"""A block that includes a checkout file (pymdownx.snippets): the page shows the file, the commands run it."""
LINKED = ("scenarios", "campaigns", "examples", "benchmarks")
"""The checkout's folders a command names by a relative path, as a user in the clone has them."""
TIMEOUT = {"fast": 240, "slow": 1200}
"""Seconds a block may take (a first run compiles the kernels; the machine is shared)."""


@dataclass
class Block:
    page: Path
    line: int
    lang: str
    body: str
    skip: str | None = None
    slow: bool = False
    expect: list[str] = field(default_factory=list)
    exit: int = 0

    @property
    def where(self) -> str:
        page = self.page.relative_to(ROOT) if self.page.is_relative_to(ROOT) else self.page.name
        return f"{page}:{self.line}"


def blocks(page: Path) -> list[Block]:
    """The runnable blocks of `page`, with the directives of the comment lines right above each."""
    text = page.read_text()
    out = []
    for m in FENCE.finditer(text):
        lang = m.group("lang").lower()
        if lang not in RUN or SNIPPET.fullmatch(m.group("body").strip()):
            continue  # shown, not run: another language, or a file of the checkout included as it is
        above = text[:m.start()].rstrip("\n").split("\n")
        b = Block(page, text.count("\n", 0, m.start()) + 1, lang, m.group("body"))
        while above and DIRECTIVE.fullmatch(above[-1].strip()):
            d = DIRECTIVE.fullmatch(above.pop().strip())
            assert d is not None
            key, value = d.group("key"), (d.group("value") or "").strip()
            if key == "skip":
                assert value, f"{b.where}: a skipped block states why (<!-- doctest: skip: REASON -->)"
                b.skip = value
            elif key == "slow":
                b.slow = True
            elif key == "expect":
                b.expect.append(value.strip('"'))
            else:
                b.exit = int(value)
        out.append(b)
    return out


def environment(tmp: Path) -> dict[str, str]:
    from absorber_ros.ros.graph import next_domain_id

    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTEST", "COV_"))}
    venv_bin = str(Path(sys.executable).parent)
    site = tmp / ".site"
    env.update(PATH=f"{venv_bin}{os.pathsep}{env.get('PATH', '')}", VIRTUAL_ENV=str(Path(venv_bin).parent),
               ROS_DOMAIN_ID=str(next_domain_id()), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", MPLBACKEND="Agg",
               PIP_TARGET=str(site), PIP_NO_DEPS="1", PIP_NO_BUILD_ISOLATION="1", PIP_DISABLE_PIP_VERSION_CHECK="1",
               PYTHONPATH=str(site), PYTHONUNBUFFERED="1")
    return env


def run_page(page: Path, tmp: Path, slow: bool) -> list[str]:
    """Run the page's blocks in order (the slow ones only if `slow`); returns what went wrong, one line each."""
    for name in LINKED:
        if (ROOT / name).is_dir():
            (tmp / name).symlink_to(ROOT / name)
    env = environment(tmp)
    failures = []
    for b in blocks(page):
        if b.skip or (b.slow and not slow):
            continue
        if b.lang == "python":
            script = tmp / f"block_{b.line}.py"
            script.write_text(b.body)
            argv = [sys.executable, str(script)]
        else:
            argv = ["bash", "-e", "-o", "pipefail", "-c", b.body]
        try:
            r = subprocess.run(argv, cwd=tmp, env=env, capture_output=True, text=True,
                               timeout=TIMEOUT["slow" if b.slow else "fast"])
        except subprocess.TimeoutExpired:
            failures.append(f"{b.where}: still running after {TIMEOUT['slow' if b.slow else 'fast']} s")
            continue
        out = r.stdout + r.stderr
        if r.returncode != b.exit:
            failures.append(f"{b.where}: exit {r.returncode}, the text says {b.exit}\n{out[-3000:]}")
        for text in b.expect:
            if text not in out:
                failures.append(f"{b.where}: the output lacks {text!r} the text claims\n{out[-3000:]}")
        if "Traceback (most recent call last)" in out:
            failures.append(f"{b.where}: a traceback\n{out[-3000:]}")
    return failures


def pages_with(slow: bool) -> list[Path]:
    return [p for p in PAGES if any(not b.skip and (b.slow or not slow) and (slow or not b.slow) for b in blocks(p))]


@pytest.mark.parametrize("page", pages_with(slow=False), ids=lambda p: str(p.relative_to(ROOT)))
def test_the_blocks_of_a_page_run_as_written(page: Path, tmp_path: Path) -> None:
    failures = run_page(page, tmp_path, slow=False)
    assert not failures, "\n\n".join(failures)


@pytest.mark.slow
@pytest.mark.parametrize("page", pages_with(slow=True), ids=lambda p: str(p.relative_to(ROOT)))
def test_the_long_blocks_of_a_page_run_as_written(page: Path, tmp_path: Path) -> None:
    failures = run_page(page, tmp_path, slow=True)
    assert not failures, "\n\n".join(failures)


def test_every_skipped_block_says_why_and_the_directives_parse(tmp_path: Path) -> None:
    page = tmp_path / "page.md"
    page.write_text("<!-- doctest: skip: needs a cluster -->\n```bash\nfalse\n```\n\n"
                    "<!-- doctest: slow -->\n<!-- doctest: expect: \"x y\" -->\n<!-- doctest: exit: 2 -->\n"
                    "```bash\nexit 2\n```\n\n```text\nnot run\n```\n\n```python\nprint(1)\n```\n")
    got = blocks(page)
    assert [(b.skip, b.slow, b.expect, b.exit, b.lang) for b in got] == [
        ("needs a cluster", False, [], 0, "bash"), (None, True, ["x y"], 2, "bash"), (None, False, [], 0, "python")]
    bare = tmp_path / "bare.md"
    bare.write_text("<!-- doctest: skip -->\n```bash\ntrue\n```\n")
    with pytest.raises(AssertionError, match="states why"):
        blocks(bare)
    for p in PAGES:  # every page's directives parse, and every skip in the docs has its reason
        blocks(p)


def test_a_block_that_fails_or_lacks_its_claimed_output_is_reported(tmp_path: Path) -> None:
    page = tmp_path / "p.md"
    page.write_text("<!-- doctest: expect: hello -->\n```bash\necho goodbye\n```\n\n```bash\nexit 3\n```\n")
    failures = run_page(page.resolve(), tmp_path / "run", slow=False) if (tmp_path / "run").mkdir() is None else []
    assert len(failures) == 2 and "lacks 'hello'" in failures[0] and "exit 3, the text says 0" in failures[1]
