"""The hover equilibrium under a wrong model: when Newton's root counts as found (pvtol.studies.equilibrium)."""

from __future__ import annotations

import numpy as np
import pytest

import pvtol
from pvtol.core.gains import gain_vector
from pvtol.studies import equilibrium
from pvtol.studies.equilibrium import STEP_TOLERANCE, TOLERANCE, converged, hover_equilibrium

GEN = pvtol.default_generated()


def test_the_readme_map_has_no_spurious_holes():
    """The README's map over m_p x l_p with the controller at its design: Newton's roots stall at residuals of
    1e-10 to 1.9e-10, rounding of terms up to omega^6; an absolute bound of 1e-10 refused 227 of them as "no
    hover equilibrium". Every point has one (the correction left is below 1e-12 there)."""
    m = pvtol.stability_map(
        "adrc", {"m_p": np.linspace(0.05, 2.0, 80), "l_p": np.linspace(0.1, 1.5, 60)}, vary="plant", crossings=False
    )
    assert not np.isnan(m.max_real).any() and not any(m.reason.ravel())
    assert int(m.stable.sum()) == 157  # the formerly refused points were all unstable: the count is unchanged


def test_a_root_at_rounding_is_found_with_its_residual_above_the_absolute_bound():
    p = GEN.default_parameters().copy()
    names = GEN.parameter_names()
    p[names.index("m_p")], p[names.index("l_p")] = 1.2, 0.9  # a point the absolute bound refused
    k = gain_vector(GEN, "adrc", GEN.default_parameters())
    eq = hover_equilibrium(GEN, "adrc", p, GEN.default_parameters(), k)
    assert eq.found and eq.reason == ""
    F, J, _ = equilibrium._functions(GEN, "adrc")
    par = equilibrium._params(GEN, "adrc", p, GEN.default_parameters(), k)
    A = np.array(J(eq.x, par))
    step = np.linalg.solve(A, np.array(F(eq.x, par)).ravel())
    assert np.abs(step).max() <= STEP_TOLERANCE * (1 + np.abs(eq.x).max())
    res = pvtol.analyze("adrc", parameters={"m_p": 1.2, "l_p": 0.9}, model_parameters={})
    assert res["stable"] is not None and res["reason"] == ""


def test_no_equilibrium_where_there_is_none():
    """A plant lighter than the thrust floor of its controller (r1 >= 0.05 g (m_v + m_p) of the model): the
    vehicle climbs whatever the controller does, so there is no hover equilibrium, and it is said."""
    res = pvtol.analyze("adrc", parameters={"m_v": 0.02, "m_p": 0.01}, model_parameters={})
    assert res["stable"] is None and res["eigenvalues"] == [] and "no hover equilibrium" in res["reason"]
    m = pvtol.stability_map("adrc", {"m_v": [0.02, 0.9]}, vary="plant", parameters={"m_p": 0.01}, crossings=False)
    assert np.isnan(m.max_real[0]) and "no hover equilibrium" in m.reason[0]
    assert np.isfinite(m.max_real[1]) and m.reason[1] == ""


def test_converged_refuses_a_large_correction_and_a_singular_jacobian():
    x = np.array([[1.0, 2.0]])
    eye = np.eye(2)[None]
    ok, c = converged(x, np.array([[0.5 * TOLERANCE, 0.0]]), eye)
    assert ok[0]  # the residual bound alone
    ok, c = converged(x, np.array([[1e-11 * 3, 0.0]]) * 10, 1e3 * eye)  # residual 3e-10, correction 3e-13
    assert ok[0] and c[0] == pytest.approx(3e-13)
    ok, c = converged(x, np.array([[3e-10, 0.0]]), 1e-3 * eye)  # the same residual, correction 3e-7: refused
    assert not ok[0] and c[0] == pytest.approx(3e-7)
    ok, c = converged(x, np.array([[3e-10, 0.0]]), np.zeros((1, 2, 2)))
    assert not ok[0] and np.isinf(c[0])
    ok, c = converged(np.array([[np.nan, 0.0]]), np.array([[0.0, 0.0]]), eye)
    assert not ok[0]
