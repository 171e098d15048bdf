"""The zero-order hold's exponentials over stacks: exp(A tau) and int_0^tau exp(A s) ds B.

For xo' = A xo + B w with w held over tau, Van Loan's augmented matrix gives both at once:
exp([[A, B], [0, 0]] tau) = [[Phi(tau), Psi(tau) B], [0, I]]. ``flows`` computes it for a
stack of m systems at once, by the algorithm the exported flight code runs at init
(docs/implementing.md), in numpy:

* scaling: X = A tau 2^-s, Y = B tau 2^-s with s the least integer >= 0 such that the
  1-norm of [[X, Y], [0, 0]] is at most 1/2 (2^-s is a power of two, so the scaling is exact);
* a degree-14 Taylor series, G = sum_{j=0}^{13} X^j / (j + 1)! by Horner, then
  exp(X) = I + X G and the held input's block F = G Y (the remainder is below
  (1/2)^15 / 15! ~ 2e-17 of the sum);
* s squarings of [[E, F], [0, I]]: F <- E F + F, E <- E E.

Every step is a stacked matrix product (numpy's matmul, one BLAS call a matrix, without
the GIL), so a map's chunk of points costs a few dozen calls, not one ``scipy.linalg.expm``
a point (whose 50-80 us a call hold the GIL). Each matrix of a stack is computed by the same
operations as alone, so its result does not depend on the others. Diagonal ``blocks`` (the
observers' separate ESOs) are computed apart, each with only its columns of B: the same
numbers as the whole matrix in exact arithmetic, with fewer operations.

The error is that of scaling and squaring: about u ||A tau||_1 (s + 1) relative to the
largest entry (u the unit roundoff); tests/test_exponential.py compares with scipy's expm.
"""

from __future__ import annotations

import math

import numpy as np

from ..contract.errors import InputError

#: the Taylor series' degree and the 1-norm the scaling brings [[X, Y], [0, 0]] to
DEGREE = 14
NORM = 0.5
_INV_FACT = tuple(1.0 / math.factorial(j + 1) for j in range(DEGREE))  # 1 / (j + 1)!, j = 0 .. DEGREE - 1


def _squarings(X: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """s per matrix: the least integer >= 0 with ||[[X, Y], [0, 0]]||_1 2^-s <= NORM (exactly, by frexp)."""
    norm = np.abs(X).sum(axis=-2).max(axis=-1, initial=0.0)
    if Y.shape[-1]:
        norm = np.maximum(norm, np.abs(Y).sum(axis=-2).max(axis=-1))
    if not np.all(np.isfinite(norm)):
        raise InputError("the exponential of a matrix with an entry that is not finite")
    mant, expo = np.frexp(norm / NORM)  # norm / NORM = mant 2^expo, mant in [0.5, 1) (0 for 0)
    s = np.where(mant == 0.5, expo - 1, expo)  # log2 of norm / NORM, rounded up
    return np.maximum(s, 0).astype(int)


def _block(A: np.ndarray, B: np.ndarray, tau: np.ndarray) -> tuple:
    """(Phi, Psi B) of a stack: A (m, k, k), B (m, k, c), tau (m,)."""
    t = np.asarray(tau, dtype=float)[:, None, None]
    X, Y = A * t, B * t
    s = _squarings(X, Y)
    scale = np.ldexp(1.0, -s)[:, None, None]
    X, Y = X * scale, Y * scale
    eye = np.broadcast_to(np.eye(A.shape[-1]), X.shape)
    G = eye * _INV_FACT[DEGREE - 1]
    for j in range(DEGREE - 2, -1, -1):
        G = eye * _INV_FACT[j] + X @ G
    E, F = eye + X @ G, G @ Y
    for level in range(1, int(s.max(initial=0)) + 1):
        sel = np.flatnonzero(s >= level)
        if sel.size == s.size:
            E, F = E @ E, E @ F + F
        else:  # the matrices that need this squaring (the same products as alone)
            Es, Fs = E[sel], F[sel]
            E, F = E.copy(), F.copy()
            E[sel], F[sel] = Es @ Es, Es @ Fs + Fs
    return E, F


def flows(A: np.ndarray, B: np.ndarray, tau, blocks=None) -> tuple:
    """(Phi(tau), Psi(tau) B) of m systems: A (m, n, n), B (m, n, c), tau (m,).

    ``blocks``: None (the whole matrix), or a sequence of (rows, columns) index arrays: diagonal
    blocks of A (no entry of A couples two of them) with the columns of B that can be non-zero in
    their rows; the entries outside them are exact zeros.
    """
    A, B = np.asarray(A, dtype=float), np.asarray(B, dtype=float)
    m, n, c = A.shape[0], A.shape[-1], B.shape[-1]
    tau = np.broadcast_to(np.asarray(tau, dtype=float), (m,))
    if blocks is None:
        return _block(A, B, tau)
    on_a, on_b = np.zeros((n, n), dtype=bool), np.zeros((n, c), dtype=bool)
    for rows, cols in blocks:
        on_a[np.ix_(rows, rows)], on_b[np.ix_(rows, cols)] = True, True
    if np.any(A[:, ~on_a] != 0) or np.any(B[:, ~on_b] != 0):
        raise InputError("A or B has non-zero entries outside the blocks given")
    phi, psi_b = np.zeros((m, n, n)), np.zeros((m, n, c))
    for rows, cols in blocks:
        rows, cols = np.asarray(rows, dtype=int), np.asarray(cols, dtype=int)
        E, F = _block(
            np.ascontiguousarray(A[:, rows[:, None], rows]), np.ascontiguousarray(B[:, rows[:, None], cols]), tau
        )
        phi[:, rows[:, None], rows] = E
        psi_b[:, rows[:, None], cols] = F
    return phi, psi_b
