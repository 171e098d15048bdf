"""State feedback design: linear-quadratic regulator (python-control's ``lqr``)."""

from __future__ import annotations

import numpy as np
import scipy.linalg


def lqr(A, B, Q, R):
    """Continuous-time LQR gain K = R^-1 B^T P, P from the algebraic Riccati equation.

    Parameters
    ----------
    A, B : array_like
        State and input matrices.
    Q, R : array_like
        State and input weights (Q >= 0, R > 0).

    Returns
    -------
    K : ndarray
        Gain, u = -K x.
    P : ndarray
        Riccati solution (scipy.linalg.solve_continuous_are).
    E : ndarray
        Closed-loop eigenvalues of A - B K.

    Examples
    --------
    >>> K, P, E = lqr([[0, 1], [0, 0]], [[0], [1]], np.eye(2), [[1]])
    >>> np.round(K, 4)
    array([[1.    , 1.7321]])
    """
    A, B, Q, R = (np.atleast_2d(np.asarray(M, dtype=float)) for M in (A, B, Q, R))
    P = scipy.linalg.solve_continuous_are(A, B, Q, R)
    K = np.linalg.solve(R, B.T @ P)
    E = np.linalg.eigvals(A - B @ K)
    return K, P, E
