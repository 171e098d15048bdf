"""M(q) is symmetric positive definite; the unforced model conserves energy (RK4 error ~ dt^4)."""

import numpy as np
import sympy as sp
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from derive.mechanics.simplify import trig_normal


@settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(theta=st.floats(-np.pi, np.pi), alpha=st.floats(-np.pi, np.pi))
def test_mass_matrix_spd(case, theta, alpha):
    f = case.gen.load("mass_matrix")
    x = np.zeros(8)
    x[2], x[3] = alpha, theta
    M = np.array(f(x=x, p=case.p)["M"])
    np.testing.assert_array_equal(M, M.T)
    assert np.linalg.eigvalsh(M).min() > 0


def test_mass_matrix_symbolic_spd(case):
    """Symmetric, and every leading principal minor is positive for all admissible parameters and angles."""
    M = case.md.lagrangian.M
    assert M == M.T
    for k in range(1, 5):
        minor = trig_normal(M[:k, :k].det())
        assert not minor.has(sp.sin, sp.cos), minor
        assert minor.is_positive is True, minor


def _rk4_energy_drift(case, dt, T=2.0):
    f = case.gen.load("plant_ode")
    E = case.gen.load("plant_energy")
    p = case.p
    u = np.zeros(2)
    d = np.zeros(3)
    x = np.array([0.0, 1.0, 0.3, 0.4, 0.5, -0.2, 1.0, 2.0])

    def rhs(z):
        return np.array(f(z, u, d, p)).ravel()

    E0 = float(E(x, p))
    for _ in range(round(T / dt)):
        k1 = rhs(x)
        k2 = rhs(x + dt / 2 * k1)
        k3 = rhs(x + dt / 2 * k2)
        k4 = rhs(x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return abs(float(E(x, p)) - E0)


def test_energy_conserved_rk4_order(case):
    drifts = [_rk4_energy_drift(case, dt) for dt in (0.04, 0.02, 0.01)]
    assert drifts[0] < 1e-6
    # the drift shrinks as dt^4: each halving divides it by about 16
    for coarse, fine in zip(drifts, drifts[1:]):
        assert 10 < coarse / fine < 24, drifts
