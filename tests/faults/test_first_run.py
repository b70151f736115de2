"""Issue 27, row 7: the first run says what it is doing, and starts only when every node is ready."""

from __future__ import annotations

import json
import subprocess

import pytest
from support import PY, ROOT, env

from absorber_ros.physics.kernel import COMPILE_NOTE
from absorber_ros.ros.graph import next_domain_id

pytestmark = pytest.mark.ros


@pytest.mark.slow  # a study of the cold numba cache: compiles every kernel in a fresh cache, 60-120 s on 2 cores
def test_a_cold_first_run_prints_the_compile_line_once_and_starts_when_the_nodes_are_ready(tmp_path):
    """numba's cache empty (a fresh install: `NUMBA_CACHE_DIR` on an empty folder): `absorber run` says once
    that the kernels compile, and the impact starts only when both nodes are ready: no foreign message, no
    late command, the same numbers as warm (the issue saw 5 foreign messages and a late command, unexplained)."""
    e = env(next_domain_id(), NUMBA_CACHE_DIR=str(tmp_path / "numba_cache"))
    r = subprocess.run([PY, "-m", "absorber_ros", "run", "--out", str(tmp_path / "run"), "--json", "--no-record"],
                       cwd=ROOT, env=e, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    assert r.stderr.count(COMPILE_NOTE) == 1, r.stderr
    d = json.loads(r.stdout)
    assert d["foreign_messages"] == 0 and d["late_commands"] == 0 and d["missed_deadlines"] == 0, json.dumps(d)
    warm = subprocess.run([PY, "-m", "absorber_ros", "run", "--out", str(tmp_path / "again"), "--json",
                           "--no-record"], cwd=ROOT, env=e, capture_output=True, text=True, timeout=600)
    assert warm.returncode == 0 and COMPILE_NOTE not in warm.stderr, warm.stderr
    assert json.loads(warm.stdout)["peak_deceleration"] == d["peak_deceleration"]
