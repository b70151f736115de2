"""`make bench` rewrites no tracked file: every benchmark writes into the git-ignored results/local/ unless it is
given `--update-results`, and keeps the command that wrote each file."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BENCH = ROOT / "benchmarks"


def run(code: str, *argv: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-c", code, *argv], cwd=BENCH, capture_output=True, text=True, timeout=60)


WRITE = ("import sys; sys.argv[0] = 'bench_probe.py'; import common; "
         "print(common.write_results('probe_' + sys.argv[1], {'x': 1}, '# probe'))")


def test_results_go_to_the_untracked_folder_unless_updating(tmp_path: Path) -> None:
    r = run(WRITE, "local_check")
    assert r.returncode == 0, r.stderr
    path = Path(r.stdout.strip().splitlines()[-1])
    try:
        assert path.parent == BENCH / "results" / "local"
        data = json.loads(path.read_text())
        assert data["command"] == "python benchmarks/bench_probe.py local_check" and data["machine"]["date"]
        ignored = subprocess.run(["git", "check-ignore", "-q", str(path)], cwd=ROOT)
        assert ignored.returncode == 0, "benchmarks/results/local/ must be git-ignored"
    finally:
        path.unlink(missing_ok=True)
        path.with_suffix(".md").unlink(missing_ok=True)


def test_update_results_writes_the_committed_folder_and_is_taken_off_argv() -> None:
    code = ("import sys; sys.argv[0] = 'bench_probe.py'; import common; "
            "print(common.out_dir(), common.UPDATE, sys.argv[1:], common.COMMAND)")
    r = run(code, "--quick", "--update-results")
    assert r.returncode == 0, r.stderr
    out, update, rest = r.stdout.split(" ", 2)
    assert Path(out) == BENCH / "results" and update == "True"
    assert rest.startswith("['--quick']") and rest.rstrip().endswith("--quick --update-results")


def test_no_benchmark_writes_a_result_file_past_common() -> None:
    """A benchmark writes its results through `common` (`write_results`, `out_dir()`), never straight into
    benchmarks/results/ (which would rewrite a tracked file on every `make bench`)."""
    direct = re.compile(r"(RESULTS|\"results\")\s*/[^\n]*\b(write_text|write_bytes|copyfile|open\()"
                        r"|(write_text|copyfile)\([^\n]*RESULTS")
    for script in sorted(BENCH.glob("bench_*.py")):
        text = script.read_text()
        assert not direct.search(text), f"{script.name} writes into benchmarks/results/ directly"
        assert "write_results" in text or "out_dir()" in text, f"{script.name} does not write through common"


def test_run_all_knows_every_benchmark_and_refuses_an_unknown_one() -> None:
    r = subprocess.run([sys.executable, str(BENCH / "run_all.py"), "--only", "nonesuch"], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 2 and "no benchmark bench_nonesuch.py" in r.stderr
    for script in BENCH.glob("bench_*.py"):
        assert script.name in r.stderr
