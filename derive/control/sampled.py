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

from dataclasses import dataclass

import sympy as sp

from ..mechanics import symbols as s
from . import alpha_adrc, closed_loop, flat_adrc, height_adrc, reference

#: the measured outputs each ESO tracks (placeholders of the values held over a period)
M = sp.symbols("m_{e1alpha} m_{e1y} m_{F1} m_{F3}", real=True)
M_CODE = ["m_e1_alpha", "m_e1_y", "m_F1", "m_F3"]
#: the known inputs of the ESOs: u_2 of (15), the applied r_1delta of (30), v_f of (44)
NU = sp.symbols(r"\nu_{u2} \nu_{r1} \nu_{vf}", real=True)
NU_CODE = ["nu_u_2", "nu_r_1delta", "nu_v_f"]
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


def _outputs_read(outputs: dict, allowed: set) -> dict:
    """The outputs whose symbols are all in ``allowed`` (what the controller reads and holds)."""
    return {n: e for n, e in outputs.items() if sp.sympify(e).free_symbols <= allowed}


def _check_zero(what: str, diff: sp.Matrix) -> None:
    """Raise AssertionError unless every entry of ``diff`` is identically zero."""
    for i, e in enumerate(diff):
        if sp.expand(e) != 0 and sp.simplify(e) != 0:
            raise AssertionError(f"{what}: entry {i} differs by {e}")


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
    return SampledLoop(loop.name, MEASURED, xo, u, m, nu, _outputs_read(outputs, allowed), A_o, B_m, B_nu, integrands)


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
