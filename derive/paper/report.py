"""generated/EQUATIONS.md: every derived result in LaTeX, numbered against the paper,
and the computed comparison with the paper's printed equations."""

from __future__ import annotations

import numpy as np
import sympy as sp

from pvtol.contract.assumptions import Assumptions

from ..control import alpha_adrc, flat_adrc, height_adrc, sliding_mode
from ..control import crosswind as wind
from ..control.observer_gains import hurwitz_gains
from ..mechanics import symbols as s
from ..mechanics.model import derive_model
from ..mechanics.simplify import is_zero
from . import printed, printed_gains

PAPER_FIXED = {"i_p": 0, "i_v": 1}


def _lx(e) -> str:
    if isinstance(e, tuple):
        return r",\quad ".join(_lx(x) for x in e)
    return sp.latex(e)


def _eq(label: str, lhs: str, rhs) -> str:
    return f"$$ {lhs} = {_lx(rhs)} \\tag{{{label}}} $$\n"


def _same(a, b) -> bool:
    if isinstance(a, tuple):
        return all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, sp.MatrixBase) or isinstance(b, sp.MatrixBase):
        a, b = sp.Matrix(a), sp.Matrix(b)
        return a.shape == b.shape and all(is_zero(x - y) for x, y in zip(a, b))
    return is_zero(sp.sympify(a) - sp.sympify(b))


def _flip(entry, derived):
    if callable(entry.theta_odd):
        return entry.theta_odd(derived)
    sub = {s.theta: -s.theta, s.dtheta: -s.dtheta}
    out = sp.sympify(derived).xreplace(sub) if not isinstance(derived, sp.MatrixBase) else derived.xreplace(sub)
    return -out if entry.theta_odd is True else out


def verdict(entry, md) -> tuple[str, object]:
    derived = entry.derived(md)
    if _same(entry.reading, derived):
        kind = "typesetting glitch" if entry.glitch else "agrees"
    elif _same(entry.reading, _flip(entry, derived)):
        kind = "real error: opposite theta convention"
    else:
        kind = "real error"
    return kind, derived


def paper_case(assumptions: Assumptions, md):
    """The derivation under the paper's assumptions (reuses ``md`` if it is that case)."""
    fixed = {k: float(v) for k, v in assumptions.fixed.items()}
    if fixed == PAPER_FIXED and list(assumptions.parameters) == ["m_v", "m_p", "l_p", "g"]:
        return md
    from fractions import Fraction

    paper = Assumptions(
        fixed={k: Fraction(v) for k, v in PAPER_FIXED.items()},
        parameters={"m_v": 0.9, "m_p": 0.3, "l_p": 0.5, "g": 9.81},
        path=assumptions.path,
    )
    return derive_model(paper)


def _control_decisions(md):
    """Printed control laws against the ones built from the derived model."""
    b_a = alpha_adrc.input_gain(md.lagrangian)
    b_y = height_adrc.input_gain(md.tangent)
    e1, e2, D1, _ = alpha_adrc.STATE
    k1, k2, _, _ = alpha_adrc.GAINS
    ey1, ey2, Dy1, _ = height_adrc.STATE
    ky1, ky2, _, _ = height_adrc.GAINS
    r1d = sp.Symbol(r"r_{1\delta}")
    e_a, e_y = sp.symbols(r"e_{1\alpha} e_{1y}")
    rows = [
        (
            "(14)-(15)",
            r"input of $\dot{\hat e}_{2\alpha}$",
            r"+u_2",
            sp.latex(b_a * s.u_2),
            "real sign error" if b_a != 1 else "agrees",
            r"(14) itself has $-u_2$: the ESO must carry the model's input gain $b_\alpha = -1/i_v$.",
        ),
        (
            "(16)",
            r"$u_2$",
            r"k_{\alpha1}e_{1\alpha} + k_{\alpha2}\hat e_{2\alpha} - \hat D_{1\alpha_d}",
            sp.latex((-k1 * e_a - k2 * e2 - D1) / b_a),
            "real sign error",
            r"with $\ddot e_\alpha = b_\alpha u_2 + D$ the law $u_2 = (-k_1 e_1 - k_2 \hat e_2 - \hat D_1)/b_\alpha$ "
            r"gives (17); the printed sign of $\hat D$ doubles the disturbance instead of cancelling it.",
        ),
        (
            "(30)",
            r"input of $\dot{\hat e}_{2y}$",
            r"+u_2",
            sp.latex(b_y * r1d),
            "typesetting glitch and real error",
            r"$u_2$ stands for $r_{1\delta}$; (29) has $-r_{1\delta}/(m_v+m_p)$, so the ESO carries $b_y r_{1\delta}$.",
        ),
        (
            "(31)",
            r"$r_{1\delta}$",
            r"(m_v + m_p)(-k_{y1}e_{1y} - k_{y2}\hat{e}_{2y} - \hat{D}_{1y_d})",
            sp.latex(sp.factor((-ky1 * e_y - ky2 * ey2 - Dy1) / b_y)),
            "real sign error",
            r"with $b_y = -1/(m_v+m_p)$ the printed law is positive feedback on $e_y$.",
        ),
        (
            "(44)",
            "cascaded observers",
            r"\dot{\hat F}_1 = F_2 + \dots,\ \dot{\hat F}_3 = F_4 + \dots,\ \dot{\hat z}_2 = \hat z_2 + \dots,\ \dot{\hat z}_3 = \hat z_2 + \dots",
            r"\dot{\hat F}_1 = \hat F_2 + \dots,\ \dot{\hat F}_3 = \hat F_4 + \dots,\ \dot{\hat z}_2 = \hat z_3 + \dots,\ \dot{\hat z}_3 = \hat z_4 + \dots",
            "typesetting glitch",
            "unmeasured $F_2, F_4$ replaced by their estimates; the $z$ chain is an integrator chain.",
        ),
    ]
    # (46)-(47): K ordering, checked numerically at the printed K
    K = [1.0, 3.0, 4.2, 3.0]
    as46 = np.roots([1, K[3], K[2], K[1], K[0]])
    as47 = np.roots([1, K[0], K[1], K[2], K[3]])
    rows.append(
        (
            "(46)-(47)",
            "closed-loop polynomial of $F$ with $K = [1\\ 3\\ 4.2\\ 3]$",
            r"s^4 + K_1 s^3 + K_2 s^2 + K_3 s + K_4",
            r"s^4 + K_4 s^3 + K_3 s^2 + K_2 s + K_1",
            "real error",
            f"(46) feeds $K_1$ back on $F_1$, so the polynomial is the derived one "
            f"(max Re of roots {max(as46.real):.3f}, Hurwitz); read as (47) prints it, "
            f"it would have max Re {max(as47.real):.3f} (not Hurwitz). The law (46) is used.",
        )
    )
    rows.append(
        (
            "(41)",
            "$r_{2\\delta}$ from $v_f$",
            r"-v_f \frac{l_p^2 m_v}{g}",
            sp.latex(sp.Symbol("v_f") / md.flat.b_f),
            "agrees",
            r"consistent with (39), but it leaves the known term $a(F) = \frac{g(m_v+m_p)}{l_p m_v}\ddot F$ of (38) "
            r"to the observer of $\zeta_{x\theta}$; with the printed gains the closed loop is unstable "
            r"(see Stability). Controller `adrc` uses the flatness inverse (37) with $F^{(4)} = v_f$ instead.",
        )
    )
    # observer gain formulas (48)-(51)
    wn, ep = sp.symbols(r"\omega_n \epsilon", positive=True)
    printed_48 = [4 * ep * wn, 2 * wn**2 + 4 * ep**2 * wn**2, 4 * ep * wn**3, wn**4]
    printed_50 = [2 * ep * wn, wn**2]
    printed_51 = [
        6 * ep * wn,
        3 * wn**2 + 12 * ep**2 * wn**2,
        12 * ep * wn**3 + 8 * ep**3 * wn**3,
        3 * wn**4 + 12 * ep**2 * wn**4,
        6 * ep * wn**5,
        wn**6,
    ]
    for eq, k, pr in (("(48), (49)", 2, printed_48), ("(50)", 1, printed_50), ("(51)", 3, printed_51)):
        got = hurwitz_gains(wn, ep, k)
        ok = all(sp.expand(a - b) == 0 for a, b in zip(got, pr))
        rows.append(
            (
                eq,
                f"observer gains, $(s^2 + 2\\epsilon\\omega_n s + \\omega_n^2)^{k}$",
                sp.latex(pr),
                sp.latex(got),
                "agrees" if ok else "real error",
                "",
            )
        )
    return rows


def _fmt(v, digits=4):
    return "[" + r"\ ".join(f"{x:.{digits}g}" for x in v) + "]"


def _sliding_mode_rows(md, design):
    """(53), (56), (57) against the derived model; returns (rows, findings)."""
    lag = md.lagrangian
    rest = {x: 0 for x in list(s.q) + list(s.dq)}
    rest.update({s.d_x: 0, s.d_y: 0, s.d_alpha: 0, s.u_2: 0})
    ydd = lag.qdd[1].xreplace(rest)
    hover = sp.solve(sp.Eq(ydd, 0), s.u_1)[0]
    pp = {s.MODEL[k]: v for k, v in printed_gains.PRINTED_PARAMETERS.items()}
    v_1 = design["sliding_mode"]["v_1"]
    fall = float(ydd.xreplace({s.u_1: v_1}).xreplace(pp))
    u_1_used = sliding_mode.law(*sp.symbols("y_d dy_d"))[0]
    rows = [
        (
            "(53)",
            "$u_1$ of the sliding mode",
            r"-5\operatorname{sign}(K_{L1}x_L)",
            sp.latex(u_1_used).replace("y_{d}", "y_d"),
            "real error",
            f"at rest the derived (5) gives $\\ddot y_v = 0$ only for $u_1 = {sp.latex(hover)}$ "
            f"(= {float(hover.xreplace(pp)):.4g} N at the printed parameters); (53) lacks this term of (A4), "
            f"so $|u_1| \\le {v_1:g}$ N and $\\ddot y_v \\le {fall:.3f}$ m/s$^2$ upright: the vehicle falls. "
            "Both `smc` variants use (A4).",
        )
    ]
    f = printed_gains.derive_findings(md, design)
    K1p, K2p = f.K_L1_printed, f.K_L2_printed
    lo, hi = f.M_range
    rows.append(
        (
            "(56)",
            "$K_{L1}$ on $(y, \\dot y)$",
            _fmt(K1p),
            sp.latex(f.K_L1_symbolic) + " = " + _fmt(f.K_L1_at_printed),
            "agrees" if printed_gains.reproduces(f.K_L1_at_printed, K1p) else "real error",
            "LQR of the derived (A2), $Q = I$, $R = 1$, Riccati equation solved symbolically; at the printed "
            f"parameters it rounds to the printed digits, as it does for ${lo:.4g} \\le m_v + m_p < {hi:.4g}$.",
        )
    )
    K2d = f.K_L2_derived
    rp = printed_gains.PRINTED_PARAMETERS
    if f.region:
        rr = np.array(f.region)
        cr, cl, cK = f.closest
        region = (
            f"At the printed $g$ the digits are reproduced only for ${rr[:, 0].min():.3g} \\le m_p/m_v \\le "
            f"{rr[:, 0].max():.3g}$ and ${rr[:, 1].min():.4g} \\le l_p \\le {rr[:, 1].max():.4g}$ "
            f"({len(rr)} points of the grid {len(printed_gains.GRID_RATIO)} x {len(printed_gains.GRID_L_P)} over "
            f"$m_p/m_v \\in [{printed_gains.GRID_RATIO[0]:g}, {printed_gains.GRID_RATIO[-1]:g}]$, "
            f"$l_p \\in [{printed_gains.GRID_L_P[0]:g}, {printed_gains.GRID_L_P[-1]:g}]$); the nearest to the "
            f"printed $m_p/m_v = {rp['m_p'] / rp['m_v']:.4g}$, $l_p = {rp['l_p']:g}$ is $m_p/m_v = {cr:.3g}$, "
            f"$l_p = {cl:.4g}$ with $K_{{L2}} = {_fmt(cK, 5)}$: a {'lighter' if cr < rp['m_p'] / rp['m_v'] else 'heavier'} "
            f"pendulum relative to the vehicle and a {'shorter' if cl < rp['l_p'] else 'longer'} rod than printed."
        )
    else:
        region = "No $(m_p/m_v, l_p)$ of the grid at the printed $g$ reproduces the printed digits."
    none_single = [k for k, v in f.single.items() if not v]
    single = (
        (
            "Varied alone, no value of "
            + ", ".join(f"${k}$" for k in none_single)
            + " (the others printed) reproduces them. "
        )
        if none_single
        else ""
    )
    printed_model = (
        "LQR on (A3) as printed does not exist: its controllability rank is "
        f"{f.rank_printed} < 6 ($\\ddot x$ and $\\ddot\\theta$ are both multiples of $\\theta - \\alpha$, "
        "so a combination of $x$ and $\\theta$ is a double integrator no input reaches), "
        "so the printed numbers were not computed from it. "
        if f.K_L2_printed_model is None
        else f"LQR on (A3) as printed gives ${_fmt(f.K_L2_printed_model)}$. "
    )
    rows.append(
        (
            "(57)",
            "$K_{L2}$ on $(\\alpha, \\dot\\alpha, x, \\dot x, \\theta, \\dot\\theta)$",
            _fmt(K2p),
            _fmt(K2d),
            "agrees" if printed_gains.reproduces(K2d, K2p) else "not reproduced",
            "LQR of the derived (A3) at the printed parameters, $Q = I$, $R = 1$, $u = -Kx$ "
            f"(largest deviation {f.dev_derived_a3:.3g} half-units of the last printed digit). "
            "State order: the six printed non-zero entries are the gain over (A3)'s "
            "$x_{L\\theta} = (\\alpha, \\dot\\alpha, x, \\dot x, \\theta, \\dot\\theta)$, with the sign pattern of the "
            f"derived gain ({'same' if f.signs_agree else 'different'} signs, the $\\theta$ convention of Appendix A); "
            "read in the $x_L$ order of (52) in which (57) places them ($x$: 119, $\\alpha$: 1) they deviate by "
            f"{f.dev_derived_52:.3g} half-units. {printed_model}{single}{region} "
            "Controller `smc-printed` runs with the printed numbers in (A3)'s order; `smc` with LQR at the "
            "parameters in use.",
        )
    )
    return rows


def _stability(md, cd, assumptions):
    lines = []
    vals = dict(zip(md.p, assumptions.parameters.values()))
    for name in ("adrc", "adrc-printed"):
        loop = cd.loops[name]
        sub = dict(vals)
        sub.update(zip(loop.k, cd.defaults[name]))
        A = np.array(loop.A_cl.xreplace(sub).evalf(), dtype=float)
        ev = np.linalg.eigvals(A)
        ev = ev[np.lexsort((ev.imag, ev.real))]
        verdict = "stable" if ev.real.max() < 0 else "UNSTABLE"
        lines.append(
            f"- `{name}`: largest real part {ev.real.max():.4f} ({verdict}); eigenvalues: "
            + ", ".join(f"{z.real:.3f}{z.imag:+.3f}j" for z in ev)
        )
    return lines


def _sampled_section(cd) -> str:
    """The sampled-data form of the observers (derive/control/sampled.py): not in the paper."""
    sl = cd.sampled["adrc"]
    blocks = [("alpha, (15)", 0, 4), ("height, (30)", 4, 8), ("F_1, (44)", 8, 10), ("F_3, (44)", 10, 16)]
    lines = [
        "\n## The controller as a flight computer runs it (not in the paper)\n",
        "The paper evaluates its controllers continuously. For a sampled controller "
        "(`sample_period`, docs/implementation-model.md) the observers (15), (30), (44) are written in their "
        "linear form $\\dot{\\hat x}_o = A_o \\hat x_o + B_m m + B_\\nu \\nu$, $m = (e_{1\\alpha}, e_{1y}, F_1, F_3)$ "
        "the measured outputs they track, $\\nu = (u_2, r_{1\\delta}, v_f)$ their known inputs, derived from the "
        "same expressions as the continuous loops and checked against them entry by entry; every "
        "discretization (forward Euler, the zero-order hold, with a computation delay) is a function of "
        "these matrices. $A_o$ is block diagonal; its blocks, with the rows of $[B_m\\ B_\\nu]$:\n",
    ]
    for name, a, b in blocks:
        A = sl.A_o[a:b, a:b]
        B = sp.Matrix.hstack(sl.B_m[a:b, :], sl.B_nu[a:b, :])
        lines.append(f"- {name}: $A = {sp.latex(A)}$, $[B_m\\ B_\\nu] = {sp.latex(B)}$\n")
    return "".join(lines)


def render(assumptions: Assumptions, md, cd, header: str) -> str:
    """The text of EQUATIONS.md."""
    out = [header.replace("# ", "<!-- ", 1).rstrip("\n").replace("\n# ", " -->\n<!-- ") + " -->\n"]
    out.append("# Equations of pvtol, derived\n")
    out.append(
        "Every result below is computed by `derive/` with sympy from the Lagrangian (1); nothing is "
        "copied from the paper. Equation numbers are the paper's.\n\n"
        "**Sign convention.** The printed kinematics $\\epsilon_p = \\epsilon_v + R_\\theta[0, l_p]^T$ put the "
        "pendulum mass at $(x_v - l_p\\sin\\theta,\\ y_v + l_p\\cos\\theta)$, and $U$ of (2) puts the thrust along "
        "$(-\\sin\\alpha, \\cos\\alpha)$: $x_v$ to the right, $y_v$ up, $\\alpha$ and $\\theta$ counter-clockwise "
        "from the vertical. This convention is used throughout. Several printed equations use the "
        "opposite $\\theta$ (clockwise): the table of differences says which.\n\n"
        "**Wind.** $d$ enters as the generalized force $[-d_x\\sin\\alpha,\\ d_y\\cos\\alpha,\\ d_\\alpha,\\ 0]^T$ "
        "exactly as printed in (2).\n"
    )
    out.append("## Assumptions\n")
    out.append("| symbol | table | value |\n|---|---|---|\n")
    for k, v in assumptions.fixed.items():
        out.append(f"| `{k}` | fixed | {float(v)!r} |\n")
    for k, v in assumptions.parameters.items():
        out.append(f"| `{k}` | parameters (symbolic; default) | {v!r} |\n")
    out.append(f"\nassumptions sha256: `{assumptions.hash}`\n")

    lag, red, tan, flat, full = md.lagrangian, md.reduced, md.tangent, md.flat, md.full
    out.append("\n## Section 2: Euler-Lagrange model\n")
    out.append(_eq("1", r"\mathcal{L}", lag.L))
    out.append(_eq("3", "M(q)", lag.M))
    out.append(_eq("3", r"C(q,\dot q)", lag.C))
    out.append(_eq("3", "G(q)", lag.G))
    for lhs, e, n in zip([r"\ddot x_v", r"\ddot y_v", r"\ddot\alpha", r"\ddot\theta"], lag.qdd, ["4", "5-6", "7", "8"]):
        out.append(_eq(n, lhs, e))
    for lhs, e, n in zip(["D_x", "D_y", r"D_\alpha", r"D_\theta"], lag.D, ["9", "10", "11", "12"]):
        out.append(_eq(n, lhs, e))
    out.append("\n## Section 3: reduced model, linearization, flat output\n")
    out.append(r"With $u_1 = \sqrt{r_1^2 + r_2^2}$, $\alpha = \operatorname{atan2}(r_2, r_1)$ (18):" + "\n\n")
    for lhs, e, n in zip([r"\ddot x_v", r"\ddot y_v", r"\ddot\theta"], red.acc, ["19", "20", "21"]):
        out.append(_eq(n, lhs, e))
    for lhs, e, n in zip(["D_x", "D_y", r"D_\theta"], red.D, ["22", "23", "24"]):
        out.append(_eq(n, lhs, e))
    out.append("States $(x_1, x_2, y_1, y_2, \\theta_1, \\theta_2)$, inputs $(r_{1\\delta}, r_{2\\delta})$:\n\n")
    out.append(_eq("25", "(A, B)", (tan.A, tan.B)))
    out.append(_eq("26", "(A_h, B_h)", (tan.A_h, tan.B_h)))
    out.append(_eq("27", "(A_{hp}, B_{hp})", (tan.A_hp, tan.B_hp)))
    out.append(_eq("33", "C_k", flat.C_k))
    out.append(_eq("33", r"\det C_k", flat.det_C_k))
    out.append(f"\nrank $C_k$ = {flat.rank_C_k}: the pair $(A_{{hp}}, B_{{hp}})$ is controllable.\n\n")
    out.append(_eq("34", r"\Gamma", flat.Gamma))
    out.append(_eq("34", "c_f", flat.c_f))
    out.append(_eq("35", "T = [c_f; c_f A; c_f A^2; c_f A^3]", flat.T))
    out.append(_eq("37", "X_{hp}", flat.X_of_F))
    out.append(_eq("37", r"r_{2\delta}", flat.r2_of_F))
    out.append(_eq("38", "F^{(4)}", flat.F4))
    out.append("\n## Appendix A: full linearization in $(u_1, u_2)$\n")
    out.append("State order $(y, \\dot y, \\alpha, \\dot\\alpha, x, \\dot x, \\theta, \\dot\\theta)$.\n\n")
    out.append(_eq("A1", "A_L", full.A_L))
    out.append(_eq("A1", "B_L", full.B_L))
    out.append(_eq("A2", "(A_{Lh}, B_{Lh})", (full.A_Lh, full.B_Lh)))
    out.append(_eq("A3", r"(A_{L\theta}, B_{L\theta})", (full.A_Ltheta, full.B_Ltheta)))

    out.append("\n## Control scheme, as built from the derived model\n")
    b_a = alpha_adrc.input_gain(md.lagrangian)
    b_y = height_adrc.input_gain(md.tangent)
    out.append(
        f"- alpha loop: $\\ddot e_\\alpha = b_\\alpha u_2 + D_{{\\alpha_d}}$ with $b_\\alpha = {sp.latex(b_a)}$; "
        "ESO (15) with input $b_\\alpha u_2$; law (16) "
        "$u_2 = (-k_{\\alpha1} e_{1\\alpha} - k_{\\alpha2}\\hat e_{2\\alpha} - \\hat D_{1\\alpha_d})/b_\\alpha$.\n"
        f"- height loop: $\\ddot e_y = b_y r_{{1\\delta}} + D_{{y_d}}$ with $b_y = {sp.latex(b_y)}$; ESO (30) "
        "with input $b_y r_{1\\delta}$; law (31) "
        "$r_{1\\delta} = (-k_{y1} e_{1y} - k_{y2}\\hat e_{2y} - \\hat D_{1y_d})/b_y$; $r_1 = g(m_v+m_p) + r_{1\\delta}$.\n"
        f"- flat loop: measured $F_1 = {sp.latex(flat_adrc.measured_flat(tan, flat)[0])}$, "
        f"$F_3 = {sp.latex(flat_adrc.measured_flat(tan, flat)[1])}$; observers (44) corrected; "
        "law (46) $v_f = -K[F_1\\ \\hat F_2\\ F_3\\ \\hat F_4]^T - \\hat z_1$; "
        f"$b_f = {sp.latex(flat.b_f)}$.\n"
        "  - `adrc-printed`: $r_{2\\delta} = v_f / b_f$ (41).\n"
        "  - `adrc`: $r_{2\\delta} = (v_f - a[F_1\\ \\hat F_2\\ F_3\\ \\hat F_4]^T)/b_f$, the flatness inverse (37) "
        f"with $F^{{(4)}} = v_f$, $a = {sp.latex(flat.a)}$.\n"
        "- auxiliary inputs (18): $u_1 = \\sqrt{r_1^2 + r_2^2}$, $\\alpha_d = \\operatorname{atan2}(r_2, r_1)$. "
        "A thrust command $r_1 \\le 0$ has no meaning there: $r_1$ is saturated below at "
        "`r1_min_fraction` $\\cdot g(m_v+m_p)$ (design.toml), the applied value drives the height ESO, "
        "and the output `r1_saturated` flags it.\n"
        "- sliding mode (A4)-(A5): $u_1 = -v_1\\operatorname{sign}(K_{L1}[y - y_d,\\ \\dot y - \\dot y_d]^T) + g(m_v+m_p)$, "
        "$u_2 = -v_2\\operatorname{sign}(K_{L2}[\\alpha, \\dot\\alpha, x, \\dot x, \\theta, \\dot\\theta]^T)$, "
        "$K_{L1}, K_{L2}$ by LQR (Q = I, R = 1) on (A2), (A3) at the parameters in use. It uses the **full state** "
        "(velocities included), as Appendix A implies; the ADRC scheme uses positions only (Assumption 2).\n"
    )

    out.append(_sampled_section(cd))
    out.append("\n## Section 4: crosswind\n")
    out.append(
        "Section 4 draws $d = (s_x w_x,\\ s_y w_y,\\ s_\\alpha w_\\alpha)$ ($s$: `[wind] scale` of design.toml), each $w$ from "
        '`rand()`, "a random number in the interval $(-1, 1)$ with the Gaussian distribution": read as a standard '
        "normal truncated to $(-1, 1)$, drawn once a step. `wind_from_uniform` (derive/control/crosswind.py) maps a uniform "
        "$u \\in [0, 1)$ to it by inverting the CDF, "
        "$w = \\Phi^{-1}(\\Phi(-1) + (u + 2^{-54})(\\Phi(1) - \\Phi(-1)))$, with the central rational branch of "
        f"Wichura's AS 241 (the argument never leaves it): {wind.AS241_SUMMARY}. It is built from $+, -, \\times, /$ "
        "only, so the virtual machine, the compiled C and the Monte Carlo kernels give the same bits.\n"
    )
    out.append("\n## Where the printed equations differ from the derivation\n")
    out.append(
        "Computed: each printed equation (as read, typesetting repaired where the intent is unambiguous) "
        "is compared symbolically with the derived one, under the paper's assumptions $i_p = 0$, $i_v = 1$, "
        "and, if they differ, with the derived one in the opposite $\\theta$ convention ($\\theta \\to -\\theta$).\n\n"
    )
    out.append("| eq. | quantity | printed | derived | verdict | note |\n|---|---|---|---|---|---|\n")
    pmd = paper_case(assumptions, md)
    for entry in printed.ENTRIES:
        kind, derived = verdict(entry, pmd)
        note = "; ".join(x for x in (entry.glitch, entry.note) if x)
        out.append(f"| {entry.eq} | {entry.what} | ${entry.printed}$ | ${_lx(derived)}$ | {kind} | {note} |\n")
    out.append(
        "\n### Control laws\n\n| eq. | quantity | printed | used | verdict | note |\n|---|---|---|---|---|---|\n"
    )
    for row in _control_decisions(pmd) + _sliding_mode_rows(pmd, cd.design):
        eq, what, pr, used, kind, note = row
        out.append(f"| {eq} | {what} | ${pr}$ | ${used}$ | {kind} | {note} |\n")

    out.append("\n## Stability at hover (default parameters and printed gains)\n\n")
    out.append(
        "Eigenvalues of the Jacobian of the whole closed loop (plant and every observer) at hover, "
        "`closed_loop_<name>_linearization`:\n\n"
    )
    out.extend(line + "\n" for line in _stability(md, cd, assumptions))
    out.append(
        "\nThe sliding-mode controller has no smooth linearization; `pvtol analyze --controller smc` reports "
        "the eigenvalues of its equivalent-control dynamics on the sliding surfaces (`smc_sliding_dynamics`).\n"
    )
    return "".join(out)
