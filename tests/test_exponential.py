"""The zero-order hold's exponentials (pvtol/core/exponential.py) against scipy's expm, on stacks and blocks.

What is checked: Phi(tau) and Psi(tau) B against scipy.linalg.expm of Van Loan's matrix, within the
error of scaling and squaring; each matrix of a stack computed as alone, bit for bit; blocks equal to the
whole matrix and zero outside; tau = 0 exactly (I, 0); bad input refused by name.
"""

import numpy as np
import pytest
import scipy.linalg

import pvtol
from pvtol.core import exponential, gains, implementation

EPS = np.finfo(float).eps
GEN = pvtol.default_generated()


def _van_loan(A, B, tau):
    n, c = A.shape[0], B.shape[1]
    M = np.zeros((n + c, n + c))
    M[:n, :n], M[:n, n:] = A, B
    E = scipy.linalg.expm(M * tau)
    return E[:n, :n], E[:n, n:]


def _observer(omega_alpha=None, pm=None):
    pm = GEN.default_parameters() if pm is None else pm
    k = gains.gain_vector(GEN, "adrc", pm, None if omega_alpha is None else {"omega_n_alpha": omega_alpha})
    A, Bm, Bnu = implementation.observer_matrices(GEN, "adrc", pm, k)
    return A, np.hstack([Bm, Bnu])


def _bound(A, B, tau):
    """Scaling and squaring's error, u ||[A, B] tau||_1 (s + 1) relative to the largest entry, with a factor
    16 for the products of the Taylor sum and the squarings (each can round once per entry)."""
    norm = max(np.abs(A * tau).sum(axis=0).max(), np.abs(B * tau).sum(axis=0).max(initial=0))
    s = max(0, int(np.ceil(np.log2(max(norm, 1e-300) / exponential.NORM))))
    return 16 * EPS * (s + 1) * max(1.0, norm)


@pytest.mark.parametrize("omega_alpha", [5.0, 20.0, 40.0])
@pytest.mark.parametrize("tau", [1e-3, 0.01, 0.05])
def test_observer_against_scipy(omega_alpha, tau):
    A, B = _observer(omega_alpha)
    phi, psi_b = (M[0] for M in exponential.flows(A[None], B[None], [tau]))
    ref_phi, ref_psi_b = _van_loan(A, B, tau)
    bound = _bound(A, B, tau)
    assert np.abs(phi - ref_phi).max() <= bound * np.abs(ref_phi).max()
    assert np.abs(psi_b - ref_psi_b).max() <= bound * max(np.abs(ref_psi_b).max(), tau)


def _exact(A, B, tau):
    """Van Loan's exponential in 40-digit arithmetic (mpmath), rounded: the reference of the random systems."""
    import mpmath

    n, c = A.shape[0], B.shape[1]
    with mpmath.workdps(40):
        M = mpmath.zeros(n + c, n + c)
        for i in range(n):
            for j in range(n):
                M[i, j] = mpmath.mpf(float(A[i, j])) * mpmath.mpf(float(tau))
            for j in range(c):
                M[i, n + j] = mpmath.mpf(float(B[i, j])) * mpmath.mpf(float(tau))
        E = mpmath.expm(M)
        out = np.array([[float(E[i, j]) for j in range(n + c)] for i in range(n)])
    return out[:, :n], out[:, n:]


def test_random_systems_against_the_exact_exponential():
    """Random systems of 1 to 12 states, ||A tau||_1 up to about 30: within the bound of the exact value."""
    rng = np.random.default_rng(4)
    for n, c in ((1, 0), (3, 2), (7, 1), (12, 4)):
        A, B = rng.standard_normal((6, n, n)), rng.standard_normal((6, n, c))
        tau = rng.uniform(0.0, 3.0, 6)
        phi, psi_b = exponential.flows(A, B, tau)
        for j in range(6):
            ref_phi, ref_psi_b = _exact(A[j], B[j], tau[j])
            bound = _bound(A[j], B[j], tau[j])
            scale = max(np.abs(ref_phi).max(), np.abs(ref_psi_b).max(initial=0))
            assert np.abs(phi[j] - ref_phi).max() <= bound * scale
            assert np.abs(psi_b[j] - ref_psi_b).max(initial=0) <= bound * scale


def test_a_stack_is_its_matrices_alone():
    """Different squarings per matrix (tau from 1e-4 to 1): each result bit for bit its own call's."""
    A, B = _observer(30.0)
    tau = np.geomspace(1e-4, 1.0, 9)
    stack = exponential.flows(np.repeat(A[None], 9, axis=0), np.repeat(B[None], 9, axis=0), tau)
    blocks = implementation.observer_blocks(GEN, "adrc")
    stack_b = exponential.flows(np.repeat(A[None], 9, axis=0), np.repeat(B[None], 9, axis=0), tau, blocks)
    for j in range(9):
        alone = exponential.flows(A[None], B[None], tau[j : j + 1])
        alone_b = exponential.flows(A[None], B[None], tau[j : j + 1], blocks)
        for s, a, sb, ab in zip(stack, alone, stack_b, alone_b):
            assert np.array_equal(s[j], a[0]) and np.array_equal(sb[j], ab[0])


def test_blocks_are_the_whole_matrix():
    """adrc's observers in their four blocks: the whole matrix's numbers within rounding, exact zeros outside."""
    blocks = implementation.observer_blocks(GEN, "adrc")
    assert [len(r) for r, _ in blocks] == [4, 4, 2, 6]
    A, B = _observer()
    whole = exponential.flows(A[None], B[None], [0.01])
    parts = exponential.flows(A[None], B[None], [0.01], blocks)
    for w, p in zip(whole, parts):
        on = np.zeros(w.shape[1:], dtype=bool)
        for rows, cols in blocks:
            on[np.ix_(rows, rows if w.shape[2] == A.shape[0] else cols)] = True
        assert not p[0][~on].any() and not w[0][~on].any()
        assert np.abs(w - p).max() <= _bound(A, B, 0.01) * np.abs(w).max()


def test_zero_interval_is_exact():
    A, B = _observer()
    phi, psi_b = exponential.flows(A[None], B[None], [0.0])
    assert np.array_equal(phi[0], np.eye(A.shape[0])) and not psi_b.any()


def test_bad_input_refused():
    A, B = _observer()
    blocks = implementation.observer_blocks(GEN, "adrc")
    A2 = A.copy()
    A2[0, 15] = 1.0  # couples two blocks
    with pytest.raises(ValueError, match="outside the blocks"):
        exponential.flows(A2[None], B[None], [0.01], blocks)
    A2 = A.copy()
    A2[0, 0] = np.inf
    with pytest.raises(ValueError, match="not finite"):
        exponential.flows(A2[None], B[None], [0.01])
