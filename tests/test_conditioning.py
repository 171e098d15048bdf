"""The tests' eigenvalue tolerances (tests/conditioning.py) hold, and are not vacuous, on known matrices."""

from __future__ import annotations

import numpy as np
from conditioning import EPS, abscissa_bound, backward_error, cluster_mean_bound, eigenvalue_bound


def test_defective_triple_moves_like_eps_to_the_third_and_its_mean_does_not():
    """A Jordan block of 3 at -1 (beside -3 and -5) under perturbations of size eps: each eigenvalue moves
    ~eps^(1/3), within the cluster bound, their mean by ~eps, within its bound; a first-order bound would be 1e10
    times too small."""
    J = np.triu(np.ones((5, 5))) * 0.5 + np.diag([-3.5, -5.5, -1.5, -1.5, -1.5])  # -3, -5, then the triple
    rng = np.random.default_rng(1)
    moves, mean_moves = [], []
    for _ in range(50):
        A = J + EPS * rng.standard_normal((5, 5))
        ev = np.linalg.eigvals(A)
        triple = ev[np.argsort(np.abs(ev + 1))[:3]]
        b = eigenvalue_bound(A, int(np.argmax(ev.real)))
        assert b["regime"] == "cluster of 3"
        moves.append(np.abs(triple + 1).max() / b["bound"])
        mean_moves.append(abs(triple.mean() + 1) / cluster_mean_bound(A, triple))
    assert max(moves) <= 1 and max(moves) > 1e-2  # the bound holds and is within two orders of what is seen
    assert max(mean_moves) <= 1


def test_simple_eigenvalue_first_order_bound():
    """A non-normal 6x6 with simple eigenvalues: perturbations of the backward error's size stay within it."""
    rng = np.random.default_rng(2)
    V = rng.standard_normal((6, 6))
    A = V @ np.diag([-0.5, -1.0, -2.0, -3.0, -5.0, -8.0]) @ np.linalg.inv(V)
    bound = abscissa_bound(A)
    b = eigenvalue_bound(A, int(np.argmax(np.linalg.eigvals(A).real)))
    assert b["regime"] == "simple" and b["bound"] == bound
    B, e = backward_error(A)  # the bound is of perturbations of the balanced matrix (as LAPACK's eigvals sees it)
    moves = []
    for _ in range(20):
        E = rng.standard_normal((6, 6))
        top = np.linalg.eigvals(B + e * 1e3 * E / np.linalg.norm(E, 2)).real.max()  # 1e3 times the backward error
        moves.append(abs(top + 0.5) / (1e3 * bound))
    assert max(moves) <= 1 and max(moves) > 1e-2
