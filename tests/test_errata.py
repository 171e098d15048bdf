"""The last errata: (53), the printed gains (56)-(57), (27)'s B_hp, and controller smc-printed.

The reference computations here are independent of derive/paper/printed_gains.py:
LQR by scipy's Riccati solver (pvtol.core.statefbk.lqr) on the generated (A2)-(A3)
(full_linearization_split), the plant's acceleration from the generated
plant_ode, and the sliding dynamics by numpy.
"""

import numpy as np
import pytest

import pvtol
from derive.paper import printed, printed_gains, report
from pvtol.core.statefbk import lqr

GEN = pvtol.default_generated()
SM = GEN.design["sliding_mode"]
K1_PRINTED = np.array(SM["K_L1_printed"])
K2_PRINTED = np.array(SM["K_L2_printed"])
#: printed decimals of (56) [1 1.8] and (57) [119 15.5 1 2.3 -141 -28], counted on the page
DEC1 = [0, 1]
DEC2 = [0, 1, 0, 1, 0, 0]
PAPER = {"m_v": 0.9, "m_p": 0.3, "l_p": 0.5, "g": 9.81}
EQUATIONS = (GEN.path("EQUATIONS.md")).read_text()


def p_of(values):
    return np.array([values[n] for n in GEN.parameter_names()], dtype=float)


def scipy_gains(values):
    out = GEN.load("full_linearization_split")(p=p_of(values))
    K1, _, _ = lqr(np.array(out["A_Lh"]), np.array(out["B_Lh"]), np.eye(2), [[1.0]])
    K2, _, _ = lqr(np.array(out["A_Ltheta"]), np.array(out["B_Ltheta"]), np.eye(6), [[1.0]])
    return K1.ravel(), K2.ravel()


def rounds_to(K, printed_gain, dec):
    return all(abs(k - p) <= 0.5 * 10.0**-d for k, p, d in zip(K, printed_gain, dec))


def row(eq):
    lines = [ln for ln in EQUATIONS.splitlines() if ln.startswith(f"| {eq} |")]
    assert len(lines) == 1, eq
    return lines[0]


def test_printed_gains_in_design_are_the_printed_numbers():
    assert list(K1_PRINTED) == [1.0, 1.8]
    assert list(K2_PRINTED) == [119.0, 15.5, 1.0, 2.3, -141.0, -28.0]
    assert [printed_gains.decimals(v) for v in K1_PRINTED] == DEC1
    assert [printed_gains.decimals(v) for v in K2_PRINTED] == DEC2


def test_53_lacks_hover_thrust():
    """(53) as printed bounds |u_1| by 5 N, below the weight: the upright vehicle accelerates down."""
    plant = GEN.load("plant_ode")
    p = p_of(PAPER)
    rest = np.zeros(8)
    hover = PAPER["g"] * (PAPER["m_v"] + PAPER["m_p"])

    def ydd(u1):
        return float(np.array(plant(x=rest, u=[u1, 0.0], d=np.zeros(3), p=p)["xdot"])[5, 0])

    assert ydd(hover) == pytest.approx(0.0, abs=1e-12)
    for u1 in (-5.0, 0.0, 5.0):  # every value -5 sign(.) takes
        assert ydd(u1) == pytest.approx((u1 - hover) / (PAPER["m_v"] + PAPER["m_p"]), rel=1e-12)
        assert ydd(u1) < -5.0
    r = row("(53)")
    assert "real error" in r and "11.77" in r and f"{ydd(5.0):.3f}" in r


def test_K_L1_reproduced_at_printed_parameters(default_case):
    K1, _ = scipy_gains(PAPER)
    assert K1 == pytest.approx([1.0, np.sqrt(1 + 2 * 1.2)], rel=1e-9)
    assert rounds_to(K1, K1_PRINTED, DEC1)
    # the symbolic solution of the Riccati equation agrees with scipy at other masses
    K1s = printed_gains.k_l1_symbolic(default_case.md.full)
    for m_v, m_p in ((0.5, 0.1), (2.0, 1.5)):
        vals = dict(PAPER, m_v=m_v, m_p=m_p)
        ref, _ = scipy_gains(vals)
        sym = [float(e.xreplace({s: vals[s.name] for s in e.free_symbols})) for e in K1s]
        assert sym == pytest.approx(ref, rel=1e-9)
    assert "| (56) |" in EQUATIONS and "agrees" in row("(56)")


def test_K_L2_not_reproduced_at_printed_parameters_in_either_order():
    _, K2 = scipy_gains(PAPER)
    # (A3)'s order (alpha, alpha', x, x', theta, theta'): close, not to the printed digits
    assert K2 == pytest.approx([121.3722, 15.6123, 1.0, 2.3565, -143.7050, -28.3841], abs=1e-3)
    assert not rounds_to(K2, K2_PRINTED, DEC2)
    assert np.all(np.abs(K2 - K2_PRINTED) < 3.0)
    assert np.array_equal(np.sign(K2), np.sign(K2_PRINTED))
    # read in the x_L order of (52) (x, x', alpha, alpha', theta, theta') they are far off
    K2_52 = K2[[2, 3, 0, 1, 4, 5]]
    assert abs(K2_52[0] - K2_PRINTED[0]) > 100
    assert "not reproduced" in row("(57)")


def test_K_L2_printed_A3_has_no_lqr_gain():
    """(A3) as printed is not controllable, so lqr() has no stabilizing gain for it."""
    A = np.array(printed.A3_READING.xreplace({s: PAPER[s.name] for s in printed.A3_READING.free_symbols}), dtype=float)
    B = np.zeros((6, 1))
    B[1] = 1.0
    C = np.hstack([np.linalg.matrix_power(A, i) @ B for i in range(6)])
    assert np.linalg.matrix_rank(C) == 4
    assert "controllability rank is 4" in row("(57)")


def test_K_L2_reproduced_in_the_region_found(default_case):
    """Where the derivation says the printed digits come back, scipy agrees; outside, not."""
    f = printed_gains.derive_findings(default_case.md, GEN.design)
    assert f.region and all(r <= 0.1 + 1e-12 for r, _ in f.region)
    assert all(0.38 <= lp <= 0.43 for _, lp in f.region)
    assert not any(f.single.values())  # no single printed parameter changed reproduces them
    r, lp, K = f.closest
    vals = dict(PAPER, m_p=r * PAPER["m_v"], l_p=lp)
    _, K2 = scipy_gains(vals)
    assert K2 == pytest.approx(K, rel=1e-8, abs=1e-9)
    assert rounds_to(K2, K2_PRINTED, DEC2)
    for r, lp in f.region[:: max(1, len(f.region) // 5)]:
        assert rounds_to(scipy_gains(dict(PAPER, m_p=r * PAPER["m_v"], l_p=lp))[1], K2_PRINTED, DEC2)
    # the printed rod with the region's mass ratio, and vice versa: not reproduced
    assert not rounds_to(scipy_gains(dict(PAPER, m_p=r * PAPER["m_v"]))[1], K2_PRINTED, DEC2)
    assert not rounds_to(scipy_gains(dict(PAPER, l_p=lp))[1], K2_PRINTED, DEC2)


def test_B_hp_last_entry_is_a_real_error(default_case):
    entry = next(e for e in printed.ENTRIES if e.eq == "(27)" and "B_hp" in e.what)
    kind, derived = report.verdict(entry, default_case.md)
    assert kind == "real error"
    vals = {s: PAPER[s.name] for s in derived.free_symbols}
    last = float(derived[3].xreplace(vals))
    assert abs(last) == pytest.approx(1 / (PAPER["l_p"] * PAPER["m_v"]))
    assert abs(last) != pytest.approx(1 / (PAPER["m_v"] + PAPER["m_p"]))
    # the rest of the printed column agrees with the derivation
    assert list(entry.reading[:3]) == list(derived[:3])
    assert "real error" in row("(27)")


def test_smc_printed_uses_the_printed_gains():
    k = pvtol.default_gains("smc-printed")
    names = pvtol.gain_names("smc-printed")
    assert names == pvtol.gain_names("smc")
    got = dict(zip(names, k))
    assert [got[f"K_L1_{i}"] for i in (1, 2)] == list(K1_PRINTED)
    assert [got[f"K_L2_{i}"] for i in range(1, 7)] == list(K2_PRINTED)
    # the law: u_2 = -v_2 sign(K_L2 (alpha, alpha', x, x', theta, theta')), independent evaluation
    # smc-printed runs smc's generated law (the manifest says so) with its own gains
    assert GEN.controller("smc-printed")["function"] == "closed_loop_smc"
    ctrl = GEN.load("controller_smc")
    rng = np.random.default_rng(3)
    p = GEN.default_parameters()
    for _ in range(20):
        x = rng.normal(scale=0.2, size=8)  # (x, y, alpha, theta, x', y', alpha', theta')
        xt = np.array([x[2], x[6], x[0], x[4], x[3], x[7]])
        u = np.array(ctrl(x=x, t=0.0, p_model=p, k=k)["u"]).ravel()
        assert u[1] == -got["v_2"] * np.sign(K2_PRINTED @ xt)


def test_smc_printed_analyze_reports_printed_sliding_dynamics():
    res = pvtol.analyze("smc-printed")
    out = GEN.load("full_linearization_split")(p=GEN.default_parameters())
    ev = []
    for A, B, K in ((out["A_Lh"], out["B_Lh"], K1_PRINTED), (out["A_Ltheta"], out["B_Ltheta"], K2_PRINTED)):
        A, B = np.array(A), np.array(B).reshape(-1, 1)
        K = K.reshape(1, -1)
        e = np.linalg.eigvals((np.eye(len(A)) - B @ K / (K @ B)) @ A)
        ev.extend(np.delete(e, np.argmin(np.abs(e))))
    ev = np.array(sorted(ev, key=lambda z: (z.real, z.imag)))
    got = np.array([complex(a, b) for a, b in res["eigenvalues"]])
    assert got == pytest.approx(ev, abs=1e-9)
    assert res["stable"]
    assert got != pytest.approx(np.array([complex(a, b) for a, b in pvtol.analyze("smc")["eigenvalues"]]), abs=1e-3)


def test_smc_printed_runs():
    r = pvtol.simulate("smc-printed", wind_seed=1)
    assert not r.metrics["diverged"] and r.metrics["t_end"] == pytest.approx(30.0)
    r0 = pvtol.simulate("smc", wind_seed=1)
    assert r.metrics["int_alpha_sq"] != pytest.approx(r0.metrics["int_alpha_sq"], rel=1e-6)
    mc = pvtol.montecarlo("smc-printed", runs=16)
    assert mc.summary["diverged"] == 0 and len(mc.runs["int_alpha_sq"]) == 16


def test_smc_printed_compiled_matches_virtual_machine():
    from pvtol.engines.compiled import compiled_backend
    from pvtol.engines.toolchain import CompilerUnavailable
    from pvtol.engines.vm import VirtualMachine

    try:
        c = compiled_backend(GEN)
    except CompilerUnavailable as exc:
        pytest.skip(str(exc))
    a = pvtol.simulate("smc-printed", wind_seed=2, horizon=5.0, backend=VirtualMachine(GEN))
    b = pvtol.simulate("smc-printed", wind_seed=2, horizon=5.0, backend=c)
    assert np.array_equal(a.x, b.x)
