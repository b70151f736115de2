"""Shared fixtures: scenarios by name with overrides, a plain open-loop runner, and the controllers'
kernel copies with states to feed them."""

from __future__ import annotations

import atexit
import math
import os
import shutil
import signal
import sys
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest

from absorber_ros.control import _kernel as py
from absorber_ros.control import kernel as kmod
from absorber_ros.control.base import ControllerConfig
from absorber_ros.control.blocks import GasState, StepModel
from absorber_ros.params import Scenario
from absorber_ros.physics import Plant, ValveCommand
from absorber_ros.scenario_file import load_scenario

ROOT = Path(__file__).resolve().parent.parent
os.environ.setdefault("MPLBACKEND", "Agg")
if "PYTEST_XDIST_WORKER" in os.environ and "DASK_TEMPORARY_DIRECTORY" not in os.environ:
    # Dask's scratch space (`temporary-directory`, default /tmp/dask-scratch-space) is shared by every cluster on the
    # machine, and a cluster that starts purges the folders it takes for stale. With -n 3 a sweep on a LocalCluster
    # whose workers were gone (not restarted) waited for ever, twice; this is the shared state it had. One a worker.
    _dask_tmp = tempfile.mkdtemp(prefix=f"absorber-dask-{os.environ['PYTEST_XDIST_WORKER']}-")
    os.environ["DASK_TEMPORARY_DIRECTORY"] = _dask_tmp
    atexit.register(shutil.rmtree, _dask_tmp, True)
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    # a shell's background job (`make test &`) starts with SIGINT ignored, and every process a test starts inherits
    # that: the Ctrl-C tests were void (`ros2 launch` and the nodes ran on through the SIGINT; seen twice). A user's
    # terminal has the default, which these tests are about.
    signal.signal(signal.SIGINT, signal.default_int_handler)


def scenario(name: str = "default", **overrides: object) -> Scenario:
    """`scenario("default", **{"impact.mass": 4.0})`."""
    return load_scenario(name, dict(overrides))


def open_loop(s: Scenario, area: float, n_steps: int | None = None, stop_on_rest: bool = True):
    """Run the plant under a constant valve area; returns the list of StepResults (initial first)."""
    plant = Plant(s)
    rng = np.random.default_rng(s.control.seed)
    res = plant.initial(rng, area)
    out = [res]
    cmd = ValveCommand.constant(area)
    n = n_steps if n_steps is not None else plant.impact_step + int(s.control.duration_max / s.control.step)
    for _ in range(n):
        res = plant.step(res.state, cmd, rng)
        out.append(res)
        if stop_on_rest and n_steps is None and res.truth.impacted and res.truth.v <= 0.0:
            break
    return out


def assert_close(a: object, b: object, key: str, rel: float = 1e-9) -> None:
    """`a` equals `b` to `rel` (relative) for floats, NaN matching NaN, recursively through dicts; else exactly."""
    if isinstance(a, dict) and isinstance(b, dict):
        for k in a:
            assert_close(a[k], b[k], f"{key}.{k}", rel)
    elif isinstance(a, float) and isinstance(b, float):
        assert (math.isnan(a) and math.isnan(b)) or abs(a - b) <= rel * max(abs(a), abs(b), 1e-300), (key, a, b)
    else:
        assert a == b, (key, a, b)


def assert_equals_in_process(ros: dict, scenario_name: str, controller: str, skip: set[str], logs: str = "") -> None:
    """Every key of the in-process run's summary is in the ROS run's, equal to 1e-9 (but the wall-clock `skip`)."""
    from absorber_ros.sim import simulate

    ref = simulate(load_scenario(scenario_name), controller).metrics
    assert set(ros) >= set(ref), set(ref) - set(ros)
    for k, v in ref.items():
        if k not in skip:
            try:
                assert_close(ros[k], v, k)
            except AssertionError as exc:
                raise AssertionError(f"{exc}\n{logs}") from exc


@contextmanager
def answers(domain: int) -> Iterator[Callable[..., bool]]:
    """A probe on `domain` that sees the valve commands; what it yields waits (`timeout`, 60 s) until one came, and
    says whether one did. A
    fault injected into a controller before its first answer (slow under load) tests something else: the plant has
    nothing to fall back from. Enter it before the run starts: a probe that joins late can miss a short run's
    commands."""
    from rclpy.qos import qos_profile_sensor_data
    from trajectory_msgs.msg import JointTrajectory

    from absorber_ros.ros.graph import Probe

    with Probe(domain) as probe:
        got: list[object] = []
        probe.node.create_subscription(JointTrajectory, "/absorber/valve/command", got.append,
                                       qos_profile_sensor_data)

        def answered(timeout: float = 60) -> bool:
            return probe.spin_until(lambda: got, timeout)

        yield answered


def pytest_sessionstart(session: pytest.Session) -> None:
    """Under pytest-xdist (``-n N``), the controlling process builds the compiled kernels (numba's cache, next to
    the sources) once before the workers start: on a fresh clone each worker would otherwise compile the same
    kernels at the same time (46 s wall for one on this 2-core machine, N times the CPU). It runs before
    xdist's own `pytest_sessionstart` (trylast), which starts the workers; without xdist nothing happens here."""
    config = session.config
    if hasattr(config, "workerinput") or not getattr(config.option, "numprocesses", None):
        return
    from absorber_ros.sim import simulate

    if kmod._load_jit() is not None:
        kmod.warm_up()
        for controller in ("passive", "assumed_kinematics"):
            simulate(scenario("default"), controller)


@pytest.fixture
def python() -> str:
    return sys.executable


def copy_of(name: str):  # type: ignore[no-untyped-def]
    if name == "python":
        return py
    pytest.importorskip("numba")
    mod = kmod._load_jit()
    if mod is None:
        pytest.skip(f"compiled kernel unavailable ({kmod.jit_status()})")
    return mod


@pytest.fixture(scope="module")
def states():
    """Estimated-like states along a closed-valve stroke of the default impact (ΔF from Eq. 38)."""
    s = scenario("default")
    cfg = ControllerConfig.from_scenario(s)
    out = []
    for r in open_loop(s, 0.0, n_steps=140)[20::15]:
        tr = r.truth
        out.append(GasState(tr.u, tr.v, tr.a, tr.p1, tr.p2, tr.T1, tr.T2, tr.m1, tr.m2,
                            cfg.mass * tr.a + tr.p2 * cfg.A2 - tr.p1 * cfg.A1))
    return cfg, out


def model_with(cfg: ControllerConfig, copy: str) -> StepModel:
    m = StepModel(cfg)
    m.K = copy_of(copy)
    m.C = tuple(float(c) for c in m.C) if m.K is py else np.asarray(m.C, dtype=float)
    return m


def assert_same_trace(a, b) -> None:  # type: ignore[no-untyped-def]
    """Two `Trace`s hold the same run: every column but compute_us (a wall timing) bit for bit, NaN and
    the sign of zero included, and the same impact time, step and bottoming."""
    assert a.columns.keys() == b.columns.keys()
    assert (a.impact_time, a.dt, a.bottomed) == (b.impact_time, b.dt, b.bottomed)
    for name, col in a.columns.items():
        if name != "compute_us":
            assert col.tobytes() == b.columns[name].tobytes(), name
