"""The crosswind of Section 4: the generated map from uniform numbers (derive/wind.py)."""

import mpmath
import numpy as np
import pytest
from scipy import stats

import pvtol
from pvtol import wind
from pvtol.backend import VirtualMachine, default_backend

SCALE = [0.5, 1.0, 0.5]


@pytest.fixture(scope="module")
def gen():
    return pvtol.default_generated()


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
    exact = [float(mpmath.sqrt(2) * mpmath.erfinv(2 * c * (mpmath.mpf(x) + mpmath.mpf(2) ** -54 - mpmath.mpf(1) / 2)))
             for x in u[:2000]]
    assert np.max(np.abs(w[:2000] - exact)) < 1e-15


def test_wind_is_the_truncated_normal():
    w = wind.wind_sequence(11, 100000, [1.0, 1.0, 1.0])
    for j in range(3):
        p = stats.kstest(w[:, j], stats.truncnorm(-1.0, 1.0).cdf).pvalue
        assert p > 1e-3, p
    assert np.corrcoef(w[:-1, 0], w[1:, 0])[0, 1] == pytest.approx(0.0, abs=0.01)  # independent steps
