"""Linearizations against CasADi AD; controllability; the flat output and its parametrization (25)-(38), (A1)-(A3)."""

import casadi as ca
import numpy as np
import sympy as sp

from derive.mechanics import flat_output as fo


def _ad_jacobians(f, names_x, x0, names_u, u0, fixed_inputs):
    syms = {n: ca.SX.sym(n, f.size1_in(n)) for n in f.name_in()}
    out = f(**syms)["xdot"]
    J = ca.Function(
        "J",
        list(syms.values()),
        [ca.jacobian(out, syms[names_x]), ca.jacobian(out, syms[names_u])],
        list(syms),
        ["Jx", "Ju"],
    )
    vals = dict(fixed_inputs)
    vals[names_x] = x0
    vals[names_u] = u0
    r = J(**vals)
    return np.array(r["Jx"]), np.array(r["Ju"])


def test_tangent_linearization_is_ad_jacobian_of_reduced_model(case):
    p = case.p
    pn = dict(zip(case.gen.parameter_names(), p))
    hover_r = np.array([pn["g"] * (pn["m_v"] + pn["m_p"]), 0.0])
    A_ad, B_ad = _ad_jacobians(
        case.gen.load("reduced_model"), "x", np.zeros(6), "r", hover_r, {"d": np.zeros(3), "p": p}
    )
    lin = case.gen.load("tangent_linearization")(p=p)
    np.testing.assert_allclose(np.array(lin["A"]), A_ad, atol=1e-12)
    np.testing.assert_allclose(np.array(lin["B"]), B_ad, atol=1e-12)
    # the split (26)-(27) is the corresponding sub-blocks
    h = case.gen.load("height_subsystem")(p=p)
    hp = case.gen.load("horizontal_pendulum_subsystem")(p=p)
    np.testing.assert_allclose(np.array(h["A_h"]), A_ad[np.ix_([2, 3], [2, 3])], atol=1e-12)
    np.testing.assert_allclose(np.array(hp["A_hp"]), A_ad[np.ix_([0, 1, 4, 5], [0, 1, 4, 5])], atol=1e-12)
    np.testing.assert_allclose(np.array(hp["B_hp"]).ravel(), B_ad[[0, 1, 4, 5], 1], atol=1e-12)


def test_full_linearization_is_ad_jacobian_of_plant(case):
    p = case.p
    pn = dict(zip(case.gen.parameter_names(), p))
    u0 = np.array([pn["g"] * (pn["m_v"] + pn["m_p"]), 0.0])
    A_ad, B_ad = _ad_jacobians(case.gen.load("plant_ode"), "x", np.zeros(8), "u", u0, {"d": np.zeros(3), "p": p})
    order = [1, 5, 2, 6, 0, 4, 3, 7]  # (y, y', alpha, alpha', x, x', theta, theta') in plant_ode's order
    lin = case.gen.load("full_linearization")(p=p)
    np.testing.assert_allclose(np.array(lin["A_L"]), A_ad[np.ix_(order, order)], atol=1e-12)
    np.testing.assert_allclose(np.array(lin["B_L"]), B_ad[order, :], atol=1e-12)


def test_controllability(case):
    flat = case.md.flat
    assert flat.rank_C_k == 4
    p = case.p
    out = case.gen.load("controllability")(p=p)
    C_k = np.array(out["C_k"])
    assert np.linalg.matrix_rank(C_k) == 4
    det_sym = float(flat.det_C_k.subs(case.numeric()))
    np.testing.assert_allclose(float(out["det_C_k"]), det_sym, rtol=1e-12)
    np.testing.assert_allclose(np.linalg.det(C_k), det_sym, rtol=1e-9)
    assert sp.simplify(flat.det_C_k) != 0


def test_flat_output_relative_degree(case):
    A, B = case.md.tangent.A_hp, case.md.tangent.B_hp
    c_f = case.md.flat.c_f
    for i in range(3):
        assert sp.simplify((c_f * A**i * B)[0]) == 0
    b_f = sp.simplify((c_f * A**3 * B)[0])
    assert b_f != 0
    assert sp.simplify(b_f - case.md.flat.b_f) == 0
    # normalised as the paper intends: F = theta_1 + ..., a function of the positions only
    assert c_f[2] == 1 and c_f[1] == 0 and c_f[3] == 0


def test_parametrization_reproduces_state_exactly(case):
    flat = case.md.flat
    A = case.md.tangent.A_hp
    X = sp.Matrix(sp.symbols("x1 x2 th1 th2"))
    r = sp.Symbol("r")
    Fs = [(flat.c_f * A**i * X)[0] for i in range(4)] + [(flat.c_f * A**4 * X)[0] + flat.b_f * r]
    sub = dict(zip(fo.F_SYMS, Fs))
    assert sp.simplify(flat.X_of_F.subs(sub) - X) == sp.zeros(4, 1)
    assert sp.simplify(flat.r2_of_F.subs(sub) - r) == 0
    # numerically through the emitted functions
    rng = np.random.default_rng(3)
    p = case.p
    fl = case.gen.load("flat_output")(p=p)
    T = np.array(fl["T"])
    hp = case.gen.load("horizontal_pendulum_subsystem")(p=p)
    A_n, B_n = np.array(hp["A_hp"]), np.array(hp["B_hp"]).ravel()
    c_f = np.array(fl["c_f"]).ravel()
    for _ in range(20):
        x = rng.normal(size=4)
        rr = rng.normal()
        F = np.concatenate(
            [T @ x, [c_f @ np.linalg.matrix_power(A_n, 4) @ x + c_f @ np.linalg.matrix_power(A_n, 3) @ B_n * rr]]
        )
        out = case.gen.load("flat_parametrization")(F=F, p=p)
        np.testing.assert_allclose(np.array(out["X_hp"]).ravel(), x, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(float(out["r_2delta"]), rr, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(np.array(fl["T_inv"]) @ T, np.eye(4), atol=1e-12)


def test_input_output_model(case):
    """(38): F^(4) along the linear system equals a (F..F''') + b_f r."""
    flat = case.md.flat
    A, B = case.md.tangent.A_hp, case.md.tangent.B_hp
    X = sp.Matrix(sp.symbols("x1 x2 th1 th2"))
    r = sp.Symbol("r")
    lhs = (flat.c_f * A**4 * X)[0] + (flat.c_f * A**3 * B)[0] * r
    Fs = [(flat.c_f * A**i * X)[0] for i in range(4)]
    rhs = flat.F4.subs(dict(zip(fo.F_SYMS[:4], Fs))).subs(fo.r_2delta, r)
    assert sp.simplify(lhs - rhs) == 0
