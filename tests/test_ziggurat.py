"""The measurement noise's standard normals: the ziggurat's tables, its C against its reference, its distribution.

What is checked: the derived tables against the literature's R and V and
their defining property (every box of area V); the C of the kernels
(generated/pvtol_ziggurat.h) against the runtime's reference
(pvtol/core/ziggurat.py) bit for bit, over a stream long enough to take the
tail and the wedges many times; that a stream's first normals do not depend
on how many are drawn; the distribution (Kolmogorov-Smirnov, moments, the
tail beyond R); bad input refused by name.
"""

import math

import numpy as np
import pytest
import scipy.stats

import pvtol
from pvtol.core import implementation, ziggurat
from pvtol.engines.batch import WindMap

EPS = np.finfo(float).eps


@pytest.fixture(scope="module")
def tables(gen):
    return gen.ziggurat()


def _stream(seed=3, run=5):
    """A run's noise stream (implementation.noise_stream of its seed)."""
    return implementation.noise_stream(np.random.SeedSequence(seed, spawn_key=(run,)))


def test_tables_are_the_literatures_and_every_box_has_area_v(tables):
    """R and V as Marsaglia and Tsang (2000) print them for 256 boxes; X_i (F_{i+1} - F_i) = V for the boxes
    1 .. 255 and X_0 f(R) = V for the base strip."""
    assert tables.R == 3.6541528853610088  # printed to 17 digits: one double
    # V is the area of the strip and the tail at R (libm's erfc: a few ulps); the printed 4.92867323399e-3
    # agrees to 11 digits (its 12th is not V(R)'s: 4.928673233975e-3)
    assert (
        abs(
            tables.V
            - (tables.R * math.exp(-(tables.R**2) / 2) + math.sqrt(math.pi / 2) * math.erfc(tables.R / math.sqrt(2)))
        )
        <= 8 * EPS * tables.V
    )
    assert abs(tables.V - 4.92867323399e-3) <= 5e-12 * tables.V
    x = np.array(tables.W) * 2.0**tables.J_BITS  # exact: W_i = X_i 2^-23
    f = np.array(tables.F)
    # F_{i+1} - F_i loses the digits that F_{i+1} and F_i share: at most 1 / (1 - F_255) ~ 44 of them (the top
    # box), so a box's area carries a relative error of a few 100 ulps at most
    area = x[1:] * (f[2:] - f[1:-1])
    assert np.all(np.abs(area - tables.V) <= 512 * EPS * tables.V)
    assert abs(x[0] * math.exp(-(tables.R**2) / 2) - tables.V) <= 8 * EPS * tables.V
    k = np.array(tables.K)
    assert k[-1] == 0 and np.all(k[:-1] > 0) and np.all(k < 2**tables.J_BITS)


def test_c_is_the_reference_bit_for_bit(gen, tables):
    """10^6 normals of one stream: the C of the kernels and the numpy reference give the same bits, and the
    stream takes the slow path's tail (|z| > R, about 260 times) and wedges (about 1.5 % of the words)."""
    n = 1_000_000
    c = WindMap(gen).normals(_stream().pool, n)
    ref = ziggurat.standard_normals(np.random.PCG64(_stream()), n, tables)
    np.testing.assert_array_equal(c, ref)
    assert (np.abs(c) > tables.R).sum() > 150


@pytest.mark.parametrize("m", [0, 1, 7, 1000, 2047, 2048, 2049, 5000])
def test_first_normals_do_not_depend_on_how_many(gen, tables, m):
    """The first m of 20000 normals are the m normals of a fresh stream (chunks of the words, slow paths across
    a chunk's end), in the reference and in C."""
    full = ziggurat.standard_normals(np.random.PCG64(_stream(8)), 20000, tables)
    np.testing.assert_array_equal(ziggurat.standard_normals(np.random.PCG64(_stream(8)), m, tables), full[:m])
    np.testing.assert_array_equal(WindMap(gen).normals(_stream(8).pool, m), full[:m])


def test_distribution(gen, tables):
    """2 x 10^5 normals: Kolmogorov-Smirnov against N(0, 1) (the seed fixed, p above 10^-3), mean and variance
    within 5 standard errors, and the count beyond R within 5 standard deviations of its Poisson mean."""
    z = WindMap(gen).normals(_stream(11).pool, 200_000)
    assert scipy.stats.kstest(z, "norm").pvalue > 1e-3
    n = z.size
    assert abs(z.mean()) < 5 / math.sqrt(n)
    assert abs(z.var() - 1) < 5 * math.sqrt(2 / n)
    expected = n * math.erfc(tables.R / math.sqrt(2))
    assert abs((np.abs(z) > tables.R).sum() - expected) < 5 * math.sqrt(expected)


def test_noise_normals_are_the_streams_in_sample_rows(gen, tables):
    """implementation.noise_normals: a row a sample, the stream's normals in order."""
    z = implementation.noise_normals(gen, 7, 50)
    ref = ziggurat.standard_normals(np.random.PCG64(implementation.noise_stream(7)), 200, tables)
    assert z.shape == (50, 4) and np.array_equal(z.ravel(), ref)


@pytest.mark.parametrize("count", [-1, 2.5, True, "3"])
def test_bad_count_is_refused_by_name(tables, count):
    with pytest.raises(ValueError, match="count = .*; allowed: an integer >= 0"):
        ziggurat.standard_normals(np.random.PCG64(1), count, tables)
    with pytest.raises(ValueError, match="count = .*; allowed: an integer >= 0"):
        WindMap(pvtol.default_generated()).normals(_stream().pool, count)
