"""The state estimator's Kalman algebra against plain NumPy on random covariances.

The estimator unrolls its 4-state filter ``[u, v, ΔF, dΔF/dt]`` by hand (upper triangle, scalar
updates); here the same step is done with matrices: ``Φ = expm(A dt)`` of the continuous model
(du/dt = v, M dv/dt = ΔF - F_pneu, dΔF/dt = D, dD/dt = 0, F_pneu linear over the step),
``P⁻ = Φ P Φᵀ + Q`` and the Joseph-form update ``(I - K H) P (I - K H)ᵀ + K R Kᵀ``.
"""

from __future__ import annotations

import importlib
from types import ModuleType
from typing import Any

import numpy as np
import pytest
from conftest import scenario
from scipy.linalg import expm

from absorber_ros.control.base import ControllerConfig

# ---------------------------------------------------------------- the one place that knows where and how
ESTIMATION_MODULES = ("absorber_ros.control.estimation", "absorber_ros.estimation")
"""Where the estimator lives (it may move under control/); the first that imports is used."""


def estimation() -> ModuleType:
    for name in ESTIMATION_MODULES:
        try:
            return importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name != name:
                raise
    raise ModuleNotFoundError(f"no estimator module among {ESTIMATION_MODULES}")


IU = np.triu_indices(4)
"""The estimator stores P as its upper triangle, row by row: uu uv uF ud vv vF vd FF Fd dd."""


def make_estimator(name: str = "noisy") -> Any:
    cfg = ControllerConfig.from_scenario(scenario(name))
    return estimation().StateEstimator(cfg)


def get_x(est: Any) -> np.ndarray:
    return np.array([est.u, est.v, est.F, est.D])


def set_x(est: Any, x: np.ndarray) -> None:
    est.u, est.v, est.F, est.D = (float(xi) for xi in x)


def get_P(est: Any) -> np.ndarray:
    P = np.zeros((4, 4))
    P[IU] = est.P
    return P + np.triu(P, 1).T


def set_P(est: Any, P: np.ndarray) -> None:
    est.P = [float(p) for p in P[IU]]


def process_noise(est: Any) -> np.ndarray:
    return np.diag([est.q_u, est.q_v, est.q_F, est.q_D])


def predict(est: Any, F_pneu_prev: float, F_pneu: float) -> None:
    est.Fp_prev = F_pneu_prev
    est._predict(F_pneu)


def update(est: Any, component: int, z: float, R: float) -> None:
    est._update(component, z, R)


# ---------------------------------------------------------------- the reference, in matrices
SCALES = np.array([1e-4, 3e-2, 50.0, 3e5])
"""Typical 1σ of u (m), v (m/s), ΔF (N), dΔF/dt (N/s): random covariances span these magnitudes."""


def random_cov(rng: np.random.Generator) -> np.ndarray:
    G = rng.standard_normal((4, 6))
    C = G @ G.T
    d = 1.0 / np.sqrt(np.diag(C))
    corr = d[:, None] * C * d[None, :]
    s = SCALES * np.exp(rng.uniform(-1.0, 1.0, 4))
    return s[:, None] * corr * s[None, :]


def transition(dt: float, M: float, F0: float, F1: float) -> tuple[np.ndarray, np.ndarray]:
    """Φ and the input term of one step: states [u, v, ΔF, D, Fp, dFp/dt], exact by the matrix exponential."""
    A = np.zeros((6, 6))
    A[0, 1] = 1.0
    A[1, 2], A[1, 4] = 1.0 / M, -1.0 / M
    A[2, 3] = 1.0
    A[4, 5] = 1.0
    E = expm(A * dt)
    return E[:4, :4], E[:4, 4:] @ np.array([F0, (F1 - F0) / dt])


def close(a: np.ndarray, b: np.ndarray, P_scale: np.ndarray, rel: float = 1e-9) -> bool:
    """Entries compared relative to sqrt(P_ii P_jj) (covariances span 18 decades)."""
    s = np.sqrt(np.outer(np.diag(P_scale), np.diag(P_scale)))
    return bool(np.all(np.abs(a - b) <= rel * s))


@pytest.mark.parametrize("seed", range(20))
def test_predict_is_phi_p_phi_t_plus_q(seed: int) -> None:
    rng = np.random.default_rng(seed)
    est = make_estimator()
    P = random_cov(rng)
    x = SCALES * rng.standard_normal(4) * 10.0
    F0, F1 = rng.uniform(100.0, 2000.0, 2)
    set_P(est, P)
    set_x(est, x)
    predict(est, F0, F1)
    Phi, b = transition(est.dt, est.M, F0, F1)
    P_ref = Phi @ P @ Phi.T + process_noise(est)
    assert close(get_P(est), P_ref, P_ref)
    x_ref = Phi @ x + b
    assert np.allclose(get_x(est), x_ref, rtol=1e-12, atol=1e-12 * np.abs(x_ref).max())


def test_predict_reference_is_not_trivial() -> None:
    """The check above can fail: Φ couples the states and Q is not zero (a missing term would show)."""
    est = make_estimator()
    Phi, _ = transition(est.dt, est.M, 0.0, 0.0)
    assert np.count_nonzero(np.triu(Phi, 1)) == 6
    assert np.all(np.diag(process_noise(est)) > 0.0)
    P = random_cov(np.random.default_rng(0))
    assert not close(Phi @ P @ Phi.T, P, P)


@pytest.mark.parametrize(("seed", "component"), [(s, c) for s in range(10) for c in (0, 2)])
def test_scalar_update_matches_joseph_form(seed: int, component: int) -> None:
    rng = np.random.default_rng(100 + seed)
    est = make_estimator()
    P = random_cov(rng)
    x = SCALES * rng.standard_normal(4)
    R = (SCALES[component] * np.exp(rng.uniform(-2.0, 1.0))) ** 2
    z = x[component] + SCALES[component] * rng.standard_normal()
    set_P(est, P)
    set_x(est, x)
    update(est, component, z, R)
    H = np.zeros((1, 4))
    H[0, component] = 1.0
    S = H @ P @ H.T + R
    K = P @ H.T / S
    IKH = np.eye(4) - K @ H
    P_joseph = IKH @ P @ IKH.T + R * (K @ K.T)
    P_simple = P - K @ H @ P
    assert close(get_P(est), P_joseph, P, rel=1e-9)
    assert close(get_P(est), P_simple, P, rel=1e-12)
    x_ref = x + (K * (z - x[component])).ravel()
    assert np.allclose(get_x(est), x_ref, rtol=1e-12, atol=1e-12 * SCALES.max())
    # the measured component's variance shrinks to P R / (P + R)
    p = P[component, component]
    assert get_P(est)[component, component] == pytest.approx(p * R / (p + R), rel=1e-9)


def test_many_steps_keep_the_covariance_symmetric_positive_definite() -> None:
    rng = np.random.default_rng(7)
    est = make_estimator()
    P = random_cov(rng)
    set_P(est, P)
    set_x(est, np.zeros(4))
    Pr = P.copy()
    Fp = 500.0
    for k in range(200):
        F1 = Fp + rng.normal(0.0, 20.0)
        predict(est, Fp, F1)
        Phi, _ = transition(est.dt, est.M, Fp, F1)
        Pr = Phi @ Pr @ Phi.T + process_noise(est)
        Fp = F1
        for comp, R in ((0, est.R_u), (2, est.R_F)):
            update(est, comp, rng.normal(), R)
            H = np.zeros((1, 4))
            H[0, comp] = 1.0
            K = Pr @ H.T / (H @ Pr @ H.T + R)
            IKH = np.eye(4) - K @ H
            Pr = IKH @ Pr @ IKH.T + R * (K @ K.T)
        if k % 20 == 0:
            assert np.linalg.eigvalsh(get_P(est)).min() > 0.0
    assert close(get_P(est), Pr, Pr, rel=1e-6)
