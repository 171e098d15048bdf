"""The controllers as a flight computer runs them: a law at the samples, observers in discrete time.

At t_k = k T_s the controller reads its measurements z_k, computes its command
u_k from them, from its observer state xo_k and from the reference at t_k, and
advances its observers by one step. This module gives the two pieces, derived
from the same expressions as the continuous loops (closed_loop.py), nothing
retyped:

* the **law**: u, and the signals the observers are driven by, as functions of
  (z, xo, t, p_model, k);
* the observers' **linear form**: the ESOs (15), (30), (44) are linear in their
  state xo, in the measured outputs they track, m = (e_1alpha, e_1y, F_1, F_3),
  and in their known inputs, nu = (u_2, r_1delta, v_f):

      xo' = A_o xo + B_m m + B_nu nu,

  A_o, B_m, B_nu being functions of (p_model, k). Any discretization of the
  period (forward Euler, the exact zero-order hold, with or without a
  computation delay) is a function of these matrices and T_s
  (pvtol/contract/sampled.py): it needs no formula of its own.

The linear form is checked here: A_o xo + B_m m + B_nu nu, with m and nu
replaced by the law's expressions, is the continuous loop's observer
right-hand side, expression for expression.

The sliding-mode law reads the full plant state (A4)-(A5) and has no observer:
its xo, m and nu are empty. The indices of the sampled loop are the continuous
loop's (closed_loop.index_integrands) of the input u the plant receives and
of the alpha set point alpha_d held from the last sample.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import sympy as sp

from ..mechanics import symbols as s
from . import alpha_adrc, closed_loop, flat_adrc, height_adrc, reference

#: the measured outputs each ESO tracks (placeholders of the values held over a period)
M = sp.symbols("m_{e1alpha} m_{e1y} m_{F1} m_{F3}", real=True)
M_CODE = ["m_e1_alpha", "m_e1_y", "m_F1", "m_F3"]
#: the known inputs of the ESOs: u_2 of (15), the applied r_1delta of (30), v_f of (44)
NU = sp.symbols(r"\nu_{u2} \nu_{r1} \nu_{vf}", real=True)
NU_CODE = ["nu_u_2", "nu_r_1delta", "nu_v_f"]
#: the input (u_1, u_2) the controller's actuator model says reaches the plant (the applied-input observers)
U_APPLIED = sp.symbols(r"u_{1\mathrm{a}} u_{2\mathrm{a}}", real=True)
U_APPLIED_CODE = ["u_1_applied", "u_2_applied"]
#: placeholders of the law's results the applied input is computed from: its command u and r_2delta
U_COMMAND = sp.symbols(r"u_{1\mathrm{c}} u_{2\mathrm{c}}", real=True)
U_COMMAND_CODE = ["u_1_command", "u_2_command"]
R_2_COMMAND = sp.Symbol(r"r_{2\delta\mathrm{c}}", real=True)
#: the alpha loop's set point alpha_d held from the last sample (for the index of (alpha_d - alpha)^2)
ALPHA_D_HELD = sp.Symbol(r"\alpha_{d,held}", real=True)
#: the measured positions (x_v, y_v, alpha, theta): the ADRC laws read these only (Assumption 2)
MEASURED = [s.x_v, s.y_v, s.alpha, s.theta]


@dataclass
class SampledLoop:
    """The sampled-data form of one controller.

    Attributes
    ----------
    name : str
    z : list of sympy.Symbol
        What the law reads: the measured positions (ADRC) or the full plant state (sliding mode).
    xo : list of sympy.Symbol
        Observer state (empty for the sliding mode).
    u : sympy.Matrix
        The command (u_1, u_2).
    m, nu : sympy.Matrix
        The observers' measured outputs and known inputs at the sample (empty for the sliding mode).
    outputs : dict of str to sympy.Expr
        The continuous loop's outputs that the controller computes from what it reads (the
        observation errors against the true, unmeasured rates are not among them).
    A_o, B_m, B_nu : sympy.Matrix
        The observers' linear form.
    integrands : sympy.Matrix
        The index integrands of the plant state, the received input (u_1, u_2), t and ALPHA_D_HELD.
    applied : sympy.Matrix
        The observers' known inputs nu as the applied input U_APPLIED realizes them, of the law's nu (NU),
        command (U_COMMAND) and r_2delta (R_2_COMMAND) (``applied_inputs``); nu where U_APPLIED is the command.
    estimates : list of (int, int)
        (j, i): observer state i estimates the measured output m_j (C of ``innovations``).
    L, A_model, B_known : sympy.Matrix
        The observers split as model and correction, xo' = A_model xo + B_known m + B_nu nu + L (m - C xo):
        A_o = A_model - L C, B_m = B_known + L (``innovations``).
    nu_inputs : list of int
        The input (0: u_1, 1: u_2) each entry of nu reads through ``applied``.
    m_dependent : list of int
        The measured outputs that read observer states (e_1alpha, through alpha_d): corrected second.
    """

    name: str
    z: list
    xo: list
    u: sp.Matrix
    m: sp.Matrix
    nu: sp.Matrix
    outputs: dict
    A_o: sp.Matrix
    B_m: sp.Matrix
    B_nu: sp.Matrix
    integrands: sp.Matrix
    applied: sp.Matrix = field(default_factory=lambda: sp.zeros(0, 1))
    estimates: list = field(default_factory=list)
    L: sp.Matrix = field(default_factory=lambda: sp.zeros(0, 0))
    A_model: sp.Matrix = field(default_factory=lambda: sp.zeros(0, 0))
    B_known: sp.Matrix = field(default_factory=lambda: sp.zeros(0, 0))
    nu_inputs: list = field(default_factory=list)
    m_dependent: list = field(default_factory=list)


def _outputs_read(outputs: dict, allowed: set) -> dict:
    """The outputs whose symbols are all in ``allowed`` (what the controller reads and holds)."""
    return {n: e for n, e in outputs.items() if sp.sympify(e).free_symbols <= allowed}


def _check_zero(what: str, diff: sp.Matrix) -> None:
    """Raise AssertionError unless every entry of ``diff`` is identically zero."""
    for i, e in enumerate(diff):
        if sp.expand(e) != 0 and sp.simplify(e) != 0:
            raise AssertionError(f"{what}: entry {i} differs by {e}")


def innovations(A_o: sp.Matrix, B_m: sp.Matrix, gains) -> tuple:
    """(estimates, L, A_model, B_known): the observers' correction L (m - C xo) apart from their model.

    Each ESO (15), (30), (44) corrects its chain with l (y - xi_1): the column of the state xi_1 that
    estimates m_j is -l on the rows the correction reaches, and B_m's column j is l there. So m_j is
    estimated by the unique state i whose column of A_o is, on its support, minus column j of B_m;
    L[:, j] = -A_o[:, i] on that support (B_m's other entries of column j are a known input, F_3 of the
    F_1 chain). Checked: the model A_model = A_o + L C and B_known = B_m - L hold none of the
    correction's gains (``gains``: the observer gain symbols).
    """
    n, n_m = A_o.shape[0], B_m.shape[1]
    C, L = sp.zeros(n_m, n), sp.zeros(n, n_m)
    estimates = []
    for j in range(n_m):
        found = []
        for i in range(n):
            rows = [r for r in range(n) if A_o[r, i] != 0]
            if rows and all(sp.simplify(A_o[r, i] + B_m[r, j]) == 0 for r in rows):
                found.append((i, rows))
        if len(found) != 1:
            raise AssertionError(f"measured output {j}: {len(found)} observer states correct with it, not one")
        i, rows = found[0]
        estimates.append((j, i))
        C[j, i] = 1
        for r in rows:
            L[r, j] = -A_o[r, i]
    A_model, B_known = sp.expand(A_o + L * C), sp.expand(B_m - L)
    leaked = (A_model.free_symbols | B_known.free_symbols) & set(gains) & L.free_symbols
    if leaked:
        raise AssertionError(f"the observers' model holds correction gains {sorted(map(str, leaked))}")
    return estimates, L, A_model, B_known


def applied_inputs(md, variant: str) -> sp.Matrix:
    """The observers' known inputs nu as the applied input (u_1^a, u_2^a) = U_APPLIED realizes them.

    nu = (u_2, r_1delta, v_f): the alpha ESO (15) takes the torque u_2^a itself; the thrust u_1^a along
    the direction alpha_d of (18) realizes r_1 = u_1^a cos(alpha_d) and r_2 = u_1^a sin(alpha_d), i.e.
    the commanded (r_1, r_2) of (18) scaled by u_1^a / u_1: the height ESO (30) takes r_1 - g (m_v + m_p),
    the flat ESO (44) the v_f that (37) or (41) turns into that r_2 (``flat_adrc.virtual_input``; r_2 is
    affine in v_f, so it is the law's v_f plus the change). The thrust floor on r_1 is inside r_1 (a limit
    the controller applies to itself); where U_APPLIED is the command, this is nu.

    Returns nu^a of the law's results (its nu = NU, its command u = U_COMMAND, its r_2delta = R_2_COMMAND):
    what the law computed is not computed again.
    """
    hover = s.to_model((s.g * (s.m_v + s.m_p)).xreplace(md.fixed))
    slope = s.to_model(flat_adrc.input_slope(md.tangent, md.flat, variant))
    if slope.free_symbols - set(s.MODEL_OF.values()):
        raise AssertionError(f"{variant}: the flat loop's input gain d r_2 / d v_f reads a signal")
    excess = U_APPLIED[0] / U_COMMAND[0] - 1
    held = sp.Matrix([U_APPLIED[1], NU[1] + excess * (NU[1] + hover), NU[2] + excess * R_2_COMMAND / slope])
    # checked on placeholders (the laws' expressions are large): r_1 = u_1^a cos(alpha_d), and v_f the inverse
    # of (37) or (41) at the scaled r_2, for r_2 what the law makes of its v_f
    ratio = U_APPLIED[0] / U_COMMAND[0]
    _check_zero(
        "the applied r_1delta is not u_1^a cos(alpha_d) - hover",
        sp.Matrix([held[1] - (ratio * (NU[1] + hover) - hover)]),
    )
    r_2 = s.to_model(flat_adrc.r_2_of(md.tangent, md.flat, variant, NU[2]))
    solved = s.to_model(flat_adrc.virtual_input(md.tangent, md.flat, variant, ratio * r_2))
    _check_zero(
        "the applied v_f is not (37) or (41) solved for it", sp.Matrix([held[2].xreplace({R_2_COMMAND: r_2}) - solved])
    )
    return held


def adrc(md, loop) -> SampledLoop:
    """The sampled form of the ADRC loop ``loop`` (closed_loop.adrc)."""
    variant = loop.parts["variant"]
    u_1, u_2, alpha_d, e_1y, observers, outputs, commands = closed_loop._adrc_signals(
        md, variant, saturate=True, model=s.to_model
    )
    m = sp.Matrix([alpha_d - s.alpha, e_1y, outputs["F_1"], outputs["F_3"]])
    nu = sp.Matrix([commands["u_2"], commands["r_1delta"], outputs["v_f"]])
    # the observers of (15), (30), (44) driven by placeholders, in the controller's model p_model
    placeholder = s.to_model(
        sp.Matrix.vstack(
            alpha_adrc.observer(md.lagrangian, M[0], NU[0]),
            height_adrc.observer(md.tangent, M[1], NU[1]),
            flat_adrc.observer(md.tangent, md.flat, NU[2], measured=(M[2], M[3])),
        )
    )
    xo = list(loop.parts["obs_state"])
    A_o, B_m, B_nu = placeholder.jacobian(xo), placeholder.jacobian(list(M)), placeholder.jacobian(list(NU))
    linear = A_o * sp.Matrix(xo) + B_m * sp.Matrix(M) + B_nu * sp.Matrix(NU)
    _check_zero(f"{loop.name}: the observers are not linear in (xo, m, nu)", placeholder - linear)
    for mat in (A_o, B_m, B_nu):
        if mat.free_symbols & (set(xo) | set(M) | set(NU) | set(s.state) | {s.t}):
            raise AssertionError(f"{loop.name}: an observer matrix depends on a signal")
    drive = dict(zip(M, m)) | dict(zip(NU, nu))
    _check_zero(
        f"{loop.name}: the linear form is not the continuous loop's observer", linear.xreplace(drive) - observers
    )
    u = sp.Matrix([u_1, u_2])
    allowed = set(MEASURED) | set(xo) | {s.t} | set(s.MODEL_OF.values()) | set(loop.k)
    for what, e in (("u", u), ("m", m), ("nu", nu)):
        if sp.Matrix(e).free_symbols - allowed:
            raise AssertionError(f"{loop.name}: {what} of the sampled law reads an unmeasured signal")
    integrands = closed_loop.index_integrands(s.u_1, s.u_2, reference.y_d()[0] - s.y_v, ALPHA_D_HELD)
    # the applied input: nu itself at the command, each entry reading one input
    applied = applied_inputs(md, variant)
    # at the command it is nu (the law's nu_u2 being its torque command)
    _check_zero(f"{loop.name}: the law's nu_u2 is not its u_2", sp.Matrix([nu[0] - u_2]))
    at_command = applied.xreplace(dict(zip(U_APPLIED, U_COMMAND))).xreplace({U_COMMAND[1]: NU[0]})
    _check_zero(f"{loop.name}: the applied input's nu at the command is not nu", at_command - sp.Matrix(NU))
    reads = set(U_APPLIED) | set(U_COMMAND) | set(NU) | {R_2_COMMAND} | set(s.MODEL_OF.values())
    if applied.free_symbols - reads:
        raise AssertionError(f"{loop.name}: the applied input's nu reads more than the law's results")
    reads = applied.jacobian(list(U_APPLIED))
    nu_inputs = []
    for r in range(reads.rows):
        on = [c for c in range(2) if reads[r, c] != 0]
        if len(on) != 1:
            raise AssertionError(f"{loop.name}: nu entry {r} reads the inputs {on}, not one")
        nu_inputs.append(on[0])
    estimates, L, A_model, B_known = innovations(A_o, B_m, set(loop.k))
    # a bumpless start sets the estimating states from m, and the current estimator corrects with m, in two
    # stages (pvtol/contract/sampled.py): the outputs that read no observer state (e_1y, F_1, F_3) correct their
    # rows first; the ones that read some (e_1alpha, through alpha_d of the outer loops) read only rows they do
    # not correct, nor the states that estimate any output, and then correct their own rows
    dm = m.jacobian(xo)
    if any(dm[j, i] != 0 for j, i in estimates):
        raise AssertionError(f"{loop.name}: a measured output reads the observer state that estimates it")
    dependent = [j for j in range(len(M)) if any(v != 0 for v in dm[j, :])]
    own = {r for r in range(len(xo)) for j in dependent if L[r, j] != 0}
    if any(dm[j, c] != 0 for j in dependent for c in own):
        raise AssertionError(f"{loop.name}: a measured output reads the rows it corrects: no two-stage correction")
    if any(L[r, j] != 0 for r in own for j in range(len(M)) if j not in dependent):
        raise AssertionError(f"{loop.name}: an output that reads no state corrects the rows of one that does")
    return SampledLoop(
        loop.name,
        MEASURED,
        xo,
        u,
        m,
        nu,
        _outputs_read(outputs, allowed),
        A_o,
        B_m,
        B_nu,
        integrands,
        applied,
        estimates,
        L,
        A_model,
        B_known,
        nu_inputs,
        dependent,
    )


def smc(md, loop) -> SampledLoop:
    """The sampled form of the sliding-mode loop ``loop`` (closed_loop.smc): the law of the full state."""
    u = sp.Matrix(loop.parts["u"])
    allowed = set(s.state) | {s.t} | set(s.MODEL_OF.values()) | set(loop.k)
    if u.free_symbols - allowed:
        raise AssertionError(f"{loop.name}: the sampled law reads a signal it has no measurement of")
    empty = sp.zeros(0, 1)
    integrands = closed_loop.index_integrands(s.u_1, s.u_2, reference.y_d()[0] - s.y_v)
    return SampledLoop(
        loop.name,
        list(s.state),
        [],
        u,
        empty,
        empty,
        _outputs_read(loop.outputs, allowed),
        sp.zeros(0, 0),
        sp.zeros(0, 0),
        sp.zeros(0, 0),
        integrands,
    )


def sampled(md, loop) -> SampledLoop:
    """The sampled form of a closed loop of closed_loop.py (ADRC or sliding mode)."""
    return adrc(md, loop) if loop.A_cl is not None else smc(md, loop)
