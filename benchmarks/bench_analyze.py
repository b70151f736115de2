"""`absorber analyze` on a recorded default run: time in-process and as a process, and what a damaged chunk costs.

    .venv/bin/python benchmarks/bench_analyze.py

The recording is written from an in-process run as the nodes publish it (tests/test_recording_support),
10 chunks of ~50 kB. Damage: one byte flipped in the middle of chunk 2; "kept" counts what `analyze`
and `--recover` read, against the mcap library's own reader (which does not check CRCs).
"""

from __future__ import annotations

import contextlib
import io
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path[:0] = [str(ROOT), str(ROOT / "tests"), str(ROOT / "tests" / "faults")]

from common import best_of, write_results  # noqa: E402
from faults_support import write_run  # noqa: E402
from mcap.reader import make_reader  # noqa: E402

from absorber_ros.cli import main  # noqa: E402
from absorber_ros.recording import open_recording, recover  # noqa: E402


def _analyze(path: Path) -> None:
    with contextlib.redirect_stdout(io.StringIO()):
        main(["analyze", str(path), "--json"])


def run() -> None:
    d = Path(tempfile.mkdtemp(prefix="bench_analyze_"))
    good = d / "run.mcap"
    write_run(good, chunk_size=50_000)
    n_total = sum(open_recording(good).counts().values())
    _analyze(good)
    in_process = best_of(lambda: _analyze(good))
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg"}
    walls = []
    for _ in range(5):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "absorber_ros", "analyze", str(good), "--json"], env=env,
                       capture_output=True, check=False)
        walls.append(time.perf_counter() - t0)
    raw = bytearray(good.read_bytes())
    with open(good, "rb") as fh:
        chunks = make_reader(fh).get_summary().chunk_indexes
    c2 = chunks[1]
    raw[c2.chunk_start_offset + c2.chunk_length // 2] ^= 0xFF
    bad = d / "bad.mcap"
    bad.write_bytes(bytes(raw))
    with open(bad, "rb") as fh:
        library = sum(1 for _ in make_reader(fh).iter_messages())
    kept = sum(open_recording(bad).counts().values())
    recovered = sum(recover(bad, d / "fixed.mcap").values())
    data = {"messages": n_total, "chunks": len(chunks), "analyze_in_process_s": in_process,
            "analyze_process_wall_s": {"best": min(walls), "median": sorted(walls)[2]},
            "damaged_chunk_2": {"kept_by_analyze": kept, "kept_by_recover": recovered, "mcap_library_reads": library}}
    md = f"""# analyze

| measure | value |
| --- | --- |
| recording | {n_total} messages in {len(chunks)} chunks |
| `analyze --json`, in-process (best of 7) | {in_process * 1e3:.1f} ms |
| `absorber analyze --json` process wall (best / median of 5) | {min(walls):.2f} s / {sorted(walls)[2]:.2f} s |
| chunk 2 damaged: kept by `analyze` / `--recover` | {kept} / {recovered} of {n_total} |
| the same file through the mcap library's reader (no CRC check) | {library} |
"""
    write_results("analyze", data, md)


if __name__ == "__main__":
    run()
