"""The controllers' hot-path shortcuts against the general path they stand for, bit for bit.

- the estimator's fused per-sample kernel call (`StateEstimator._filter`, `_kernel.est_fuse_k`) against
  the separate steps it fuses (`_track_mass`, `_pseudo_u`, `_kf`, `_identify_mass`, `_gas`), in both
  kernel copies, on sensors that take every branch (ideal, noisy, latency, unknown mass, no displacement
  sensor with exact and with estimated temperatures);
- the unchecked constructors of the per-step objects (`base.step_command`, `base.valve_command`)
  against the dataclasses' own.
"""

from __future__ import annotations

import math

import pytest
from conftest import scenario

from absorber_ros.control import _kernel as py
from absorber_ros.control import estimation, make_controller
from absorber_ros.control import kernel as kmod
from absorber_ros.control.base import ControllerConfig, StepCommand, step_command, valve_command
from absorber_ros.control.blocks import GasState
from absorber_ros.control.estimation import StateEstimator
from absorber_ros.errors import CommandError
from absorber_ros.physics import ValveCommand
from absorber_ros.sim import run_loop


class ByParts(StateEstimator):
    """`StateEstimator` with `_filter` as the separate steps it fuses, one after the other."""

    def _filter(self, p1: float, p2: float, um: float, am: float, T1m: float, T2m: float, p_ok: bool) -> GasState:
        cfg, M = self.cfg, self.M
        Fp = p2 * cfg.A2 - p1 * cfg.A1
        self._track_mass(p1, p2)
        if math.isfinite(um):
            has_u, z_u, R_u = True, um, self.R_u
        else:
            ug, Rg = self._pseudo_u(p1, p2, T1m, T2m)
            has_u, z_u, R_u = math.isfinite(ug), ug, Rg + self.R_u
        has_F = self.a_enabled and math.isfinite(am)
        self._kf(Fp, has_u, z_u, R_u, has_F, M * am + Fp if has_F else 0.0)
        if p_ok:
            self._identify_mass(am, Fp)
        return self._gas(self.u, self.v, (self.F - Fp) / self.M, p1, p2, T1m, T2m, self.F)


def recorded(scen: str, overrides: dict, name: str) -> tuple[ControllerConfig, list]:
    """The samples a closed loop of `name` saw and the actual command its estimator was told after each."""
    s = scenario(scen, **overrides)
    ctrl = make_controller(name, s)
    seq = []
    inner = ctrl.step

    def record(sample):  # type: ignore[no-untyped-def]
        out = inner(sample)
        seq.append((sample, ctrl.est.cmds[-1]))
        return out

    ctrl.step = record  # type: ignore[method-assign]
    run_loop(s, ctrl, timed=False)
    return ControllerConfig.from_scenario(s), seq


def trail(est: StateEstimator) -> tuple:
    return (est.u, est.v, est.F, est.D, tuple(est.P), est.m2_track, est.Fp_prev, est.M, est.v_onset, est.phase,
            est.notes, est.valve_closed_so_far)


CASES = [
    ("default", {}, "assumed_kinematics"),
    ("noisy", {}, "two_stage"),
    ("realistic", {}, "assumed_kinematics"),
    ("realistic_unknown_mass", {}, "constant_valve"),
    ("noisy", {"sensors.displacement.enabled": False}, "assumed_kinematics"),
    ("default", {"sensors.displacement.enabled": False}, "constant_valve"),
]


@pytest.mark.parametrize("copy", ["python", "numba"])
@pytest.mark.parametrize("scen,overrides,name", CASES)
def test_fused_estimator_step_is_the_separate_steps_bit_for_bit(monkeypatch, copy: str, scen: str,
                                                                 overrides: dict, name: str) -> None:
    if copy == "python":
        monkeypatch.setattr(estimation, "kernel", lambda: py)
    elif kmod._load_jit() is None:
        pytest.skip(f"compiled kernel unavailable ({kmod.jit_status()})")
    cfg, seq = recorded(scen, overrides, name)
    fused, parts = StateEstimator(cfg), ByParts(cfg)
    assert (fused._K is py) == (copy == "python")
    moving = 0
    for sample, cmd in seq:
        a, b = fused.update(sample), parts.update(sample)
        assert repr(a) == repr(b)
        assert repr(trail(fused)) == repr(trail(parts))
        moving += a.state is not None
        fused.commanded(cmd)
        parts.commanded(cmd)
    assert moving > 100


def test_unchecked_constructors_build_the_same_objects() -> None:
    cmd = ValveCommand((1e-6, 2e-6, 3e-6), 7)
    fast = valve_command((1e-6, 2e-6, 3e-6), 7)
    assert type(fast) is ValveCommand and fast == cmd and repr(fast) == repr(cmd) and hash(fast) == hash(cmd)
    args = (cmd, "gidp", -170.0, 12.0, -171.0, 1e-5, "", 2e-6, 5.0, ("a note",))
    sc = step_command(*args)
    assert type(sc) is StepCommand and sc == StepCommand(*args) and repr(sc) == repr(StepCommand(*args))


@pytest.mark.parametrize("bad", [(), (1e-6, math.nan), (math.inf,), (1e-6, -math.inf, math.inf)])
def test_valve_command_still_refuses_what_the_dataclass_refuses(bad: tuple) -> None:
    with pytest.raises(CommandError):
        valve_command(bad, 3)
