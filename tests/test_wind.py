"""The crosswind of Section 4: the generated map from uniform numbers (derive/control/crosswind.py)."""

import mpmath
import numpy as np
import pytest
from scipy import stats

from pvtol.engines import wind
from pvtol.engines.select import default_backend
from pvtol.engines.vm import VirtualMachine

SCALE = [0.5, 1.0, 0.5]


def _uniform_samples(n, seed=0):
    """Uniform doubles of numpy, with both ends and the middle of [0, 1) among them."""
    ends = [0.0, 2.0**-53, 0.5 - 2.0**-53, 0.5, 1.0 - 2.0**-53]
    return np.concatenate([ends, np.random.default_rng(seed).random(n)])


def test_wind_map_c_equals_vm_and_is_accurate(gen):
    u = _uniform_samples(30000)
    U = np.stack([u, u[::-1], np.roll(u, 7)], axis=1)
    d_c = default_backend(gen).wind(U, SCALE)
    d_vm = VirtualMachine(gen).wind(U, SCALE)
    np.testing.assert_array_equal(d_c, d_vm)
    w = default_backend(gen).wind(U, [1.0, 1.0, 1.0])[:, 0]
    np.testing.assert_array_equal(w * 0.5, d_c[:, 0])
    assert np.abs(w).max() <= 1.0 and np.abs(w[5:]).max() < 1.0  # +-1 only at the two end samples
    assert w[0] == -w[4] and w[2] == -w[3]  # symmetric: u and 1 - 2^-53 - u
    mpmath.mp.dps = 40
    c = mpmath.erf(1 / mpmath.sqrt(2))
    exact = [
        float(mpmath.sqrt(2) * mpmath.erfinv(2 * c * (mpmath.mpf(x) + mpmath.mpf(2) ** -54 - mpmath.mpf(1) / 2)))
        for x in u[:2000]
    ]
    assert np.max(np.abs(w[:2000] - exact)) < 1e-15


def test_wind_is_the_truncated_normal():
    w = wind.wind_sequence(11, 100000, [1.0, 1.0, 1.0])
    for j in range(3):
        p = stats.kstest(w[:, j], stats.truncnorm(-1.0, 1.0).cdf).pvalue
        assert p > 1e-3, p
    assert np.corrcoef(w[:-1, 0], w[1:, 0])[0, 1] == pytest.approx(0.0, abs=0.01)  # independent steps


def test_wind_map_of_one_run_is_one_components_code(gen):
    """generated/wind.c maps a run's values by the code of one component (emit_batch._wind_one): the generated
    wind_from_uniform's components must all be that function of their own u and scale, else derive refuses,
    naming the component; its value is the component's for any u and scale."""
    import casadi as ca

    from derive.emit import batch_kernels as emit_batch

    fn = gen.load("wind_from_uniform")
    one = emit_batch._wind_one(fn)
    u, s = np.array([0.1, 0.5, 0.93]), np.array([0.5, 2.0, -1.5])
    np.testing.assert_array_equal([float(one(u[i], s[i])) for i in range(3)], np.asarray(fn(u, s)).ravel())
    x, y = ca.SX.sym("u", 3), ca.SX.sym("scale", 3)
    other = ca.Function("w", [x, y], [ca.vertcat(y[0] * x[0], y[1] * x[1] * x[1], y[2] * x[2])], ["u", "scale"], ["d"])
    with pytest.raises(ValueError, match="component 1 is not component 0's function"):
        emit_batch._wind_one(other)
    renamed = ca.Function("w", [x, y], [y * x], ["v", "scale"], ["d"])
    with pytest.raises(ValueError, match=r"expected \(u, scale\) -> d of 3 components"):
        emit_batch._wind_one(renamed)
