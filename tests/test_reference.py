"""The reference y_d(t): the branch-free form used by the closed loops equals MATLAB's gauss2mf."""

import numpy as np
import pytest
import sympy as sp
from hypothesis import given, settings
from hypothesis import strategies as st

from derive.control import reference as r


@settings(max_examples=100, deadline=None)
@given(
    sig1=st.floats(0.2, 5),
    c1=st.floats(-5, 15),
    gap=st.floats(0, 10),
    sig2=st.floats(0.2, 5),
    amp=st.floats(-2, 2),
    t=st.floats(-10, 40),
)
def test_branch_free_equals_gauss2mf(sig1, c1, gap, sig2, amp, t):
    vals = {r.sigma_1: sig1, r.c_1: c1, r.sigma_2: sig2, r.c_2: c1 + gap, r.amplitude: amp, r.t: t}
    want = float(r.gauss2mf_piecewise().subs(vals))
    got = float(r.gauss2mf().subs(vals))
    assert got == pytest.approx(want, rel=1e-12, abs=1e-300)
    yd, dyd = r.y_d()
    dwant = float(sp.diff(r.gauss2mf_piecewise(), r.t).subs(vals))
    assert float(dyd.subs(vals)) == pytest.approx(dwant, rel=1e-9, abs=1e-300)


def test_simulated_reference_is_gauss2mf():
    import pvtol

    res = pvtol.simulate("adrc", horizon=30.0)
    t = res.t
    d = pvtol.default_generated().design["reference"]
    expect = np.where(
        t < d["c_1"],
        np.exp(-((t - d["c_1"]) ** 2) / (2 * d["sigma_1"] ** 2)),
        np.where(t > d["c_2"], np.exp(-((t - d["c_2"]) ** 2) / (2 * d["sigma_2"] ** 2)), 1.0),
    )
    np.testing.assert_allclose(res.signals["y_d"], d["A_ref"] * expect, rtol=1e-12, atol=1e-300)
