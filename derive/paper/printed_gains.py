"""The printed sliding-mode gains (56)-(57) against LQR of (A2)-(A3), derived.

Appendix A says K_L1 = lqr(A_Lh, B_Lh, eye(2), 1) and
K_L2 = lqr(A_Ltheta, B_Ltheta, eye(6), 1) (MATLAB, u = -K x); (56)-(57)
print the numbers as 8-vectors over the x_L of (52),
(x, x', y, y', alpha, alpha', theta, theta'). This module finds out which
model, which parameters and which state order give those numbers to their
printed digits:

* K_L1 from the Riccati equation of (A2) solved symbolically:
  K_L1 = [1, sqrt(1 + 2 (m_v + m_p))] (Q = I, R = 1), and the range of
  m_v + m_p for which it rounds to the printed digits.
* K_L2 numerically (a 6-state Riccati equation): at the printed parameters
  on the derived (A3) and on (A3) as printed (derive/paper/printed.py), with the
  printed entries read in the order of (A3) and in the order of (52); then,
  since the derived A_Ltheta depends on g, m_p/m_v and l_p only, the set of
  (m_p/m_v, l_p) at the printed g, and each printed parameter alone, for
  which the LQR gain rounds to the printed digits.

The printed numbers are read from design.toml ([sliding_mode] K_L1_printed,
K_L2_printed); their printed digits are read from the values (1.8 has one
decimal, 119 none). The results go to generated/EQUATIONS.md.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import sympy as sp

from ..mechanics import symbols as s
from . import printed

#: printed parameters of Section 4
PRINTED_PARAMETERS = {"m_v": 0.9, "m_p": 0.3, "l_p": 0.5, "g": 9.81}
#: (A3)'s state order, the order of sliding_mode.surfaces
ORDER_A3 = ("alpha", "alpha'", "x", "x'", "theta", "theta'")
#: the same six states in the order of x_L of (52)
ORDER_52 = ("x", "x'", "alpha", "alpha'", "theta", "theta'")
#: the search grid over (m_p/m_v, l_p) at the printed g
GRID_RATIO = np.linspace(0.0, 0.4, 81)
GRID_L_P = np.linspace(0.30, 0.60, 121)
#: one printed parameter varied alone: (name, grid) in the form (m_p/m_v, l_p, g)
SINGLE_SCANS = {
    "m_p/m_v": np.linspace(0.0, 2.0, 401),
    "l_p": np.linspace(0.05, 2.0, 391),
    "g": np.linspace(1.0, 20.0, 381),
}


def decimals(value: float) -> int:
    """Printed decimals of a design.toml value (1.8 -> 1, 119.0 -> 0).

    Parameters
    ----------
    value : float
        A gain as written in design.toml.

    Returns
    -------
    int
    """
    text = repr(float(value))
    if "e" in text:
        raise ValueError(f"printed gain {value!r}: write it in plain decimal notation")
    frac = text.split(".")[1]
    return 0 if frac == "0" else len(frac)


def reproduces(K, printed_gain) -> bool:
    """True if every entry of ``K`` rounds to the printed entry at its printed digits.

    Parameters
    ----------
    K : sequence of float
        Computed gain.
    printed_gain : sequence of float
        Printed gain (design.toml values).

    Returns
    -------
    bool
    """
    return all(abs(k - p) <= 0.5 * 10.0 ** -decimals(p) + 1e-12 for k, p in zip(K, printed_gain))


def deviation(K, printed_gain) -> float:
    """Largest |K - printed| in units of the printed last digit's half (<= 1 reproduces).

    Parameters
    ----------
    K : sequence of float
        Computed gain.
    printed_gain : sequence of float
        Printed gain.

    Returns
    -------
    float
    """
    return max(abs(k - p) / (0.5 * 10.0 ** -decimals(p)) for k, p in zip(K, printed_gain))


def lqr_gain(A, B, q: float = 1.0, r: float = 1.0) -> np.ndarray:
    """LQR gain K (u = -K x) with Q = q I, R = r, from the stable invariant subspace
    of the Hamiltonian matrix (numpy only; fast enough for the parameter grid).

    Parameters
    ----------
    A : array_like (n, n)
    B : array_like (n, 1)
    q, r : float
        Weights.

    Returns
    -------
    ndarray (n,)
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float).reshape(-1, 1)
    n = A.shape[0]
    H = np.block([[A, -B @ B.T / r], [-q * np.eye(n), -A.T]])
    w, V = np.linalg.eig(H)
    V = V[:, w.real < 0]
    if V.shape[1] != n:
        raise ValueError("LQR: the Hamiltonian has eigenvalues on the imaginary axis (not stabilizable)")
    P = np.real(V[n:] @ np.linalg.inv(V[:n]))
    return (B.T @ P).ravel() / r


def k_l1_symbolic(full):
    """K_L1 of (A2) from its Riccati equation, solved with sympy (Q = I, R = 1).

    Parameters
    ----------
    full : FullLinearization
        Derived (A1)-(A3).

    Returns
    -------
    sympy.Matrix (1, 2)
    """
    A, B = full.A_Lh, full.B_Lh
    p1, p2, p3 = sp.symbols("p_1 p_2 p_3", real=True)
    P = sp.Matrix([[p1, p2], [p2, p3]])
    eqs = A.T * P + P * A - P * B * B.T * P + sp.eye(2)
    sols = sp.solve([eqs[0, 0], eqs[0, 1], eqs[1, 1]], [p1, p2, p3], dict=True)
    at = {s.m_v: sp.Rational(9, 10), s.m_p: sp.Rational(3, 10)}
    for sol in sols:
        Pn = P.xreplace(sol).xreplace(at)
        if all(v.is_real and v > 0 for v in Pn.eigenvals()):  # the stabilizing (P > 0) solution
            K = B.T * P.xreplace(sol)
            return K.applyfunc(
                lambda e: sp.simplify(
                    e.replace(lambda x: x.is_Pow and x.exp == sp.S.Half, lambda x: sp.sqrt(sp.factor(x.base)))
                )
            )
    raise AssertionError("no positive definite solution of the Riccati equation of (A2)")


def _numeric(M, values):
    sub = {s.MODEL[k]: v for k, v in values.items()}
    return np.array(M.xreplace(sub).evalf(), dtype=float)


def controllability_rank(A, B) -> int:
    """Rank of [B, AB, ..., A^(n-1) B], symbolic.

    Parameters
    ----------
    A, B : sympy.Matrix

    Returns
    -------
    int
    """
    n = A.shape[0]
    cols, v = [], B
    for _ in range(n):
        cols.append(v)
        v = A * v
    return sp.Matrix.hstack(*cols).rank(simplify=True)


def _values(ratio, l_p, g, m_v=PRINTED_PARAMETERS["m_v"]):
    return {"m_v": m_v, "m_p": ratio * m_v, "l_p": l_p, "g": g}


def in_order_52(K_a3):
    """A gain over (A3)'s order, rearranged to the order of (52) (and back: the map is an involution)."""
    idx = [ORDER_A3.index(n) for n in ORDER_52]
    return [K_a3[i] for i in idx]


@dataclass
class GainFindings:
    """What the derivation says about (56)-(57); see the module docstring."""

    K_L1_printed: list
    K_L2_printed: list
    K_L1_symbolic: sp.Matrix
    K_L1_at_printed: list
    M_range: tuple  # m_v + m_p for which K_L1 rounds to the printed digits
    K_L2_derived: list  # LQR of the derived (A3) at the printed parameters, order of (A3)
    K_L2_printed_model: list | None  # LQR of (A3) as printed (None: not stabilizable)
    dev_derived_a3: float  # printed read in (A3)'s order against K_L2_derived
    dev_derived_52: float  # printed read in (52)'s order against K_L2_derived
    rank_derived: int  # controllability rank of the derived (A3)
    rank_printed: int  # controllability rank of (A3) as printed
    single: dict  # parameter -> list of values that reproduce with the others at the printed values
    region: list  # [(m_p/m_v, l_p)] at the printed g that reproduce
    closest: tuple  # (m_p/m_v, l_p, K) in region nearest the printed (m_p/m_v, l_p)
    signs_agree: bool  # sign pattern of the printed K_L2 = that of the derived LQR gain


def derive_findings(md, design) -> GainFindings:
    """Compare (56)-(57) with LQR of the derived (A2)-(A3).

    Parameters
    ----------
    md : ModelDerivation
        The derivation under the paper's assumptions (i_p = 0, i_v = 1).
    design : dict
        design.toml as read by ``load_design``.

    Returns
    -------
    GainFindings
    """
    sm = design["sliding_mode"]
    # the check is of the paper's lqr(..., eye(n), 1), whatever the design's Q_weight, R_weight
    K1p, K2p = list(sm["K_L1_printed"]), list(sm["K_L2_printed"])
    full = md.full
    pp = PRINTED_PARAMETERS

    K1s = k_l1_symbolic(full)
    K1n = [float(v) for v in _numeric(K1s, pp).ravel()]
    # range of m_v + m_p: K_L1_2 = sqrt(1 + 2 M) is increasing in M
    Msym = sp.Symbol("M", positive=True)
    k12 = K1s[1].xreplace({s.m_p: Msym - s.m_v})
    half = 0.5 * 10.0 ** -decimals(K1p[1])
    lo, hi = (float(sp.solve(sp.Eq(k12, K1p[1] + d), Msym)[0]) for d in (-half, half))

    A_t, B_t = full.A_Ltheta, full.B_Ltheta
    # the derived A_Ltheta depends on g, m_p/m_v and l_p only
    ratio = sp.Symbol("rho", positive=True)
    if (A_t.xreplace({s.m_p: ratio * s.m_v}).applyfunc(sp.simplify)).has(s.m_v):
        raise AssertionError("A_Ltheta is expected to depend on m_p/m_v only")

    def K2(values, A=A_t):
        return [float(v) for v in lqr_gain(_numeric(A, values), _numeric(B_t, values))]

    rank_derived = controllability_rank(A_t, B_t)
    rank_printed = controllability_rank(printed.A3_READING, B_t)
    if rank_derived != 6:
        raise AssertionError(f"derived (A3) has controllability rank {rank_derived}, expected 6")
    # (A3) as printed: x'' = a (theta - alpha), theta'' = c (theta - alpha), so c x - a theta is a double
    # integrator no input reaches: no stabilizing Riccati solution, no lqr() gain
    K2pm = K2(pp, printed.A3_READING) if rank_printed == 6 else None
    args = [s.MODEL[k] for k in PRINTED_PARAMETERS]
    f_A = sp.lambdify(args, A_t, "numpy")
    B_num = _numeric(B_t, pp)

    def K2(values):
        return [float(v) for v in lqr_gain(np.array(f_A(*[values[k] for k in PRINTED_PARAMETERS]), dtype=float), B_num)]

    if B_t.free_symbols:
        raise AssertionError("B_Ltheta is expected to be constant")
    K2d = K2(pp)
    r0, l0, g0 = pp["m_p"] / pp["m_v"], pp["l_p"], pp["g"]
    single = {}
    for name, grid in SINGLE_SCANS.items():
        hits = []
        for v in grid:
            args = {"m_p/m_v": (v, l0, g0), "l_p": (r0, v, g0), "g": (r0, l0, v)}[name]
            if reproduces(K2(_values(*args)), K2p):
                hits.append(float(v))
        single[name] = hits
    region, best = [], None
    for r in GRID_RATIO:
        for lp in GRID_L_P:
            K = K2(_values(r, lp, g0))
            if reproduces(K, K2p):
                region.append((float(r), float(lp)))
                dist = np.hypot((r - r0) / r0, (lp - l0) / l0)
                if best is None or dist < best[0]:
                    best = (dist, (float(r), float(lp), K))
    signs = all(np.sign(a) == np.sign(b) for a, b in zip(K2p, K2d))
    return GainFindings(
        K_L1_printed=K1p,
        K_L2_printed=K2p,
        K_L1_symbolic=K1s,
        K_L1_at_printed=K1n,
        M_range=(lo, hi),
        K_L2_derived=K2d,
        K_L2_printed_model=K2pm,
        rank_derived=rank_derived,
        rank_printed=rank_printed,
        dev_derived_a3=deviation(K2d, K2p),
        dev_derived_52=deviation(in_order_52(K2d), K2p),
        single=single,
        region=region,
        closest=best[1] if best else None,
        signs_agree=bool(signs),
    )
