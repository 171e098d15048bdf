"""Symbolic Jacobians of q'' against CasADi AD and central finite differences.

Tolerances:
* sympy against AD: both evaluate the same exact derivative in double
  precision with different operation orders; entries are O(1..100), so
  agreement to 1e-9 (absolute and relative) leaves a wide margin over rounding.
* against central differences with h = 1e-6 (1 + |z|): truncation error
  ~ h^2 |f'''| / 6 ~ 1e-11 and rounding ~ eps |f| / h ~ 1e-8 for |f| < 100,
  so 1e-5 (absolute and relative) bounds both with margin.
"""

import casadi as ca
import numpy as np
import pytest
import sympy as sp
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from derive.mechanics import symbols as s

VARS = list(s.q) + list(s.dq) + list(s.u) + list(s.d)


@pytest.fixture(scope="module")
def jac_sets(case):
    qdd = case.md.lagrangian.qdd
    J = qdd.jacobian(VARS)
    sym = sp.lambdify(VARS + case.md.p, J, "numpy")
    f = case.gen.load("plant_ode")
    x, u, d, p = (ca.SX.sym(n, f.size1_in(n)) for n in ("x", "u", "d", "p"))
    xdot = f(x=x, u=u, d=d, p=p)["xdot"]
    z = ca.vertcat(x, u, d)
    ad = ca.Function("J", [z, p], [ca.jacobian(xdot[4:], z)])
    return sym, ad, f


def _finite_difference(f, z, p):
    J = np.zeros((4, z.size))
    for i in range(z.size):
        h = 1e-6 * (1 + abs(z[i]))
        zp, zm = z.copy(), z.copy()
        zp[i] += h
        zm[i] -= h
        fp = np.array(f(zp[:8], zp[8:10], zp[10:], p)).ravel()[4:]
        fm = np.array(f(zm[:8], zm[8:10], zm[10:], p)).ravel()[4:]
        J[:, i] = (fp - fm) / (2 * h)
    return J


angles = st.floats(-1.3, 1.3)
rates = st.floats(-5, 5)
states = st.tuples(
    st.floats(-10, 10),
    st.floats(-10, 10),
    angles,
    angles,
    rates,
    rates,
    rates,
    rates,
    st.floats(0, 30),
    st.floats(-10, 10),
    st.floats(-1, 1),
    st.floats(-1, 1),
    st.floats(-1, 1),
)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(z=states)
def test_jacobians_agree(jac_sets, case, z):
    sym, ad, f = jac_sets
    z = np.array(z, dtype=float)
    p = case.p
    J_sym = np.array(sym(*z, *p), dtype=float)
    J_ad = np.array(ad(z, p))
    J_fd = _finite_difference(f, z, p)
    np.testing.assert_allclose(J_ad, J_sym, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(J_fd, J_sym, rtol=1e-5, atol=1e-5)
