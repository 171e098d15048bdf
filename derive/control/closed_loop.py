"""The closed loops of Section 3 on the nonlinear model (as derived), and their linearization.

ADRC (Figure 2 and 4): the height law (31) gives r_1 = g (m_v + m_p) + r_1delta,
the flat-output law gives r_2delta = r_2, (18) gives u_1 and alpha_d, and the
alpha law (16) gives u_2. Only the positions (x, y, alpha, theta) are used
(Assumption 2). The closed-loop state is the plant state followed by the
observer states of (15), (30) and (44).

A thrust command r_1 <= 0 has no meaning in (18) (u_1 would be the length of a
vector pointing down, alpha_d would flip by pi): r_1 is saturated below at
r1_min_fraction * g (m_v + m_p) > 0 and the output ``r1_saturated`` reports it.

Sliding mode (A4)-(A5): full state feedback, no observer.

Plant and controller have separate parameters: the plant's (3) uses ``p``, and
everything the controller computes from parameters (cancellation terms, input
gains b_alpha, b_y, b_f, the measured flat output F = theta - x / l_p, the hover
thrust, the LQR surfaces of the sliding mode) uses the controller's model of them,
``p_model`` (symbols.MODEL_OF). With p_model = p the loops are the paper's.

Each loop also keeps its expressions for the controller designed on the plant,
derived with one set of parameter symbols (``ClosedLoop.matched``): the
numbers of p_model = p are those of the single-parameter derivation bit for
bit, which the split expressions are not (sympy combines a plant factor with a
controller factor, (m_v + m_p) / (m_v + m_p) = 1 say, only when both are the
same symbols). The runtime runs these whenever p_model equals p.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import sympy as sp

from ..mechanics import symbols as s
from . import alpha_adrc, flat_adrc, height_adrc, reference, sliding_mode

r1_min_fraction = sp.Symbol("r_{1,min}", positive=True)

CONTROLLERS = {
    "adrc": "flatness-based ADRC, r_2delta from the flatness inverse (37) with F^(4) = v_f",
    "adrc-printed": "flatness-based ADRC, r_2delta from (41) as printed",
    "smc": "sliding-mode control (A4)-(A5), LQR surfaces, full state",
    "smc-printed": "sliding-mode control (A4)-(A5), surfaces with the printed gains (56)-(57), full state",
}

#: Performance indices, integrated along the RK4 steps (name: what is integrated). The
#: common ones are defined the same for every controller and are the only ones on
#: which controllers are compared; a controller may add indices of its own.
COMMON_INDICES = {
    "int_alpha_sq": "alpha^2: roll attitude about level flight",
    "int_u1_sq": "u_1^2: thrust effort",
    "int_u2_sq": "u_2^2: roll-torque effort",
    "ise_ey": "(y_d - y)^2: height tracking error",
    "hover_alpha_sq": "alpha^2 over the hover window [(c_1 + c_2)/2, c_2] of y_d's plateau: whether the loop settled",
    "hover_theta_sq": "theta^2 over the hover window [(c_1 + c_2)/2, c_2] of y_d's plateau: whether the loop settled",
}
#: Indices of the ADRC loops only: the alpha loop (16) tracks alpha_d of (18), not 0.
ADRC_INDICES = {"ise_e_alpha": "(alpha_d - alpha)^2: tracking error of the alpha loop (16)"}


@dataclass
class ClosedLoop:
    """One controller closed around the nonlinear plant.

    Attributes
    ----------
    name : str
        Controller name used by the API and the CLI.
    state, state_code : list
        Closed-loop state symbols and their names (plant state first).
    k, k_code : list
        Gain symbols (runtime input ``k``) and their names.
    xdot : sympy.Matrix
        Closed-loop right-hand side.
    outputs : dict of str to sympy.Expr
        Signals for figures and indices.
    integrands : sympy.Matrix
        Integrands of the indices ``index_names``.
    index_names : list of str
        Names of the indices: COMMON_INDICES, then the controller's own.
    A_cl : sympy.Matrix or None
        Jacobian of xdot at hover (ADRC only).
    parts : dict
        Separate controller and observer expressions (naive evaluation path).
    matched : dict
        ``xdot``, ``outputs``, ``integrands`` of the same loop with the controller
        designed on the plant (p_model = p), in the plant's symbols only.
    """

    name: str
    state: list
    state_code: list
    k: list
    k_code: list
    xdot: sp.Matrix
    outputs: dict
    integrands: sp.Matrix
    index_names: list
    A_cl: sp.Matrix | None = None
    parts: dict = field(default_factory=dict)
    matched: dict = field(default_factory=dict)


REF_GAINS = list(reference.REFERENCE)
REF_CODE = [reference.CODE_NAMES[x] for x in REF_GAINS]


def hover_window():
    """1 on the hover window [(c_1 + c_2)/2, c_2], the second half of y_d's plateau, else 0: where a loop that
    settled holds the vehicle and the pendulum still (the settled index of pvtol.studies.simulation)."""
    start = (reference.c_1 + reference.c_2) / 2
    return sp.Piecewise((1, s.t >= start), (0, True)) * sp.Piecewise((1, s.t <= reference.c_2), (0, True))


def index_integrands(u_1, u_2, e_y, alpha_d=None) -> sp.Matrix:
    """The integrands of COMMON_INDICES, then of ADRC_INDICES where ``alpha_d`` (the alpha loop's set point) is
    given."""
    w = hover_window()
    common = [s.alpha**2, u_1**2, u_2**2, e_y**2, w * s.alpha**2, w * s.theta**2]
    return sp.Matrix(common + ([] if alpha_d is None else [(alpha_d - s.alpha) ** 2]))


def _designed_on_plant(expr):
    """The controller's model map when it is the plant (p_model = p): the expression itself."""
    return expr


def _plant_rhs(md, u_1, u_2):
    sub = {s.u_1: u_1, s.u_2: u_2}
    return sp.Matrix(list(s.dq) + [e.xreplace(sub) for e in md.lagrangian.qdd])


def _adrc_signals(md, variant: str, saturate: bool, inject=None, model=s.to_model):
    """Control signals and observer right-hand sides of the ADRC scheme.

    ``model`` maps an expression of the controller to the parameters it is
    computed from: its model p_model (symbols.to_model) or, for the loop
    designed on the plant, the plant's own (``_designed_on_plant``).

    ``inject`` ({break point: expression}, see derive/control/loop_breaks.py) adds a
    signal at the loop-breaking points u_1, u_2, r_1delta, r_2delta after the
    controller has computed (and its observers have used) its own command there.
    The last value returned is the dict of those commands.
    """
    w = {"u_1": 0, "u_2": 0, "r_1delta": 0, "r_2delta": 0}
    w.update(inject or {})
    tan, flat = md.tangent, md.flat
    y_d, _ = reference.y_d()
    hover_thrust = (s.g * (s.m_v + s.m_p)).xreplace(md.fixed)
    # height loop (31)
    e_1y = y_d - s.y_v
    r_1delta = height_adrc.law(tan, e_1y)
    r_1 = hover_thrust + r_1delta
    r_1_applied = sp.Max(r_1, r1_min_fraction * hover_thrust) if saturate else r_1
    # horizontal-pendulum loop (46) with (41) or (37)
    v_f, r_2 = flat_adrc.law(tan, flat, variant)
    # auxiliary inputs (18)
    r_1_18, r_2_18 = r_1_applied + w["r_1delta"], r_2 + w["r_2delta"]
    u_1_cmd = sp.sqrt(r_1_18**2 + r_2_18**2)
    alpha_d = sp.atan2(r_2_18, r_1_18)
    # alpha loop (16)
    u_2_cmd, eso_alpha, e_1alpha, _ = alpha_adrc.law_and_observer(md.lagrangian, alpha_d)
    u_1, u_2 = u_1_cmd + w["u_1"], u_2_cmd + w["u_2"]
    commands = {"u_1": u_1_cmd, "u_2": u_2_cmd, "r_1delta": r_1_applied - hover_thrust, "r_2delta": r_2}
    eso_y = height_adrc.observer(tan, e_1y, r_1_applied - hover_thrust)
    eso_f = flat_adrc.observer(tan, flat, v_f)
    F_1, F_3 = flat_adrc.measured_flat(tan, flat)
    F_true = flat_adrc.true_flat(tan, flat)
    outputs = {
        "u_1": u_1,
        "u_2": u_2,
        "alpha_d": alpha_d,
        "y_d": y_d,
        "e_y": e_1y,
        "r_1": r_1_applied,
        "r_2": r_2,
        "v_f": v_f,
        "F_1": F_1,
        "F_3": F_3,
        "O_alpha": e_1alpha - alpha_adrc.STATE[0],
        "O_y": e_1y - height_adrc.STATE[0],
        "O_F1": F_1 - flat_adrc.STATE_F1[0],
        "O_F3": F_3 - flat_adrc.STATE_F3[0],
        "O_F2": F_true[1] - flat_adrc.STATE_F1[1],
        "O_F4": F_true[3] - flat_adrc.STATE_F3[1],
        "r1_saturated": sp.Piecewise((1, r_1 < r1_min_fraction * hover_thrust), (0, True)),
    }
    observers = sp.Matrix.vstack(eso_alpha, eso_y, eso_f)
    # the controller knows the parameters only through its model: p_model
    outputs = {name: model(e) for name, e in outputs.items()}
    commands = {name: model(e) for name, e in commands.items()}
    return model(u_1), model(u_2), model(alpha_d), e_1y, model(observers), outputs, commands


def _adrc_loop(md, variant: str, model):
    """xdot, outputs, integrands and the separate parts of the ADRC closed loop (saturated thrust)."""
    u_1, u_2, alpha_d, e_y, observers, outputs, _ = _adrc_signals(md, variant, saturate=True, model=model)
    xdot = sp.Matrix.vstack(_plant_rhs(md, u_1, u_2), observers)
    integrands = index_integrands(u_1, u_2, e_y, alpha_d)
    return xdot, outputs, integrands, sp.Matrix([u_1, u_2]), observers


def adrc(md, variant: str) -> ClosedLoop:
    """The ADRC closed loop; ``variant`` is 'inverse' (adrc) or 'printed' (adrc-printed)."""
    name = {"inverse": "adrc", "printed": "adrc-printed"}[variant]
    obs_state = list(alpha_adrc.STATE) + list(height_adrc.STATE) + list(flat_adrc.STATE_F1) + list(flat_adrc.STATE_F3)
    obs_code = alpha_adrc.CODE + height_adrc.CODE + flat_adrc.CODE
    k = list(alpha_adrc.GAINS) + list(height_adrc.GAINS) + list(flat_adrc.GAINS) + [r1_min_fraction] + REF_GAINS
    k_code = alpha_adrc.GAIN_CODE + height_adrc.GAIN_CODE + flat_adrc.GAIN_CODE + ["r1_min_fraction"] + REF_CODE
    state = s.state + obs_state
    state_code = [s.CODE_NAMES[x] for x in s.state] + obs_code

    xdot, outputs, integrands, u, observers = _adrc_loop(md, variant, s.to_model)
    nom = dict(zip(("xdot", "outputs", "integrands"), _adrc_loop(md, variant, _designed_on_plant)))
    index_names = list(COMMON_INDICES) + list(ADRC_INDICES)

    # linearization at hover (saturation inactive there) for the controller designed on the
    # plant (p_model = p): plant at rest, observers at zero, no wind, zero reference
    lu_1, lu_2, _, _, lobs, _, _ = _adrc_signals(md, variant, saturate=False, model=_designed_on_plant)
    lin = sp.Matrix.vstack(_plant_rhs(md, lu_1, lu_2), lobs).xreplace(
        {reference.amplitude: 0, s.d_x: 0, s.d_y: 0, s.d_alpha: 0}
    )
    at_hover = {x: 0 for x in state}
    A_cl = lin.jacobian(state).xreplace(at_hover)
    A_cl = A_cl.applyfunc(lambda e: sp.factor(e) if e.free_symbols else e)

    parts = {
        "u": u,
        "observer_rhs": observers,
        "obs_state": obs_state,
        "obs_code": obs_code,
        "variant": variant,
    }
    return ClosedLoop(name, state, state_code, k, k_code, xdot, outputs, integrands, index_names, A_cl, parts, nom)


def smc(md, name: str = "smc") -> ClosedLoop:
    """The sliding-mode closed loop (A4)-(A5).

    ``name`` is 'smc' (K_L1, K_L2 by LQR at run time) or 'smc-printed'
    (the printed (56)-(57)): the same law, with other gain defaults.
    """
    if name not in ("smc", "smc-printed"):
        raise ValueError(f"unknown sliding-mode controller {name!r}; allowed: smc, smc-printed")
    y_d, dy_d = reference.y_d()
    e_y = y_d - s.y_v
    u_1, u_2, sig_y, sig = sliding_mode.law(y_d, dy_d)

    def loop(model):
        u_1m = model(u_1.xreplace(md.fixed))  # the hover thrust of (A4) from the controller's model
        outputs = {
            "u_1": u_1m,
            "u_2": u_2,
            "alpha_d": sp.Integer(0),
            "y_d": y_d,
            "e_y": e_y,
            "sigma_y": sig_y,
            "sigma": sig,
        }
        return _plant_rhs(md, u_1m, u_2), outputs, index_integrands(u_1m, u_2, e_y)

    xdot, outputs, integrands = loop(s.to_model)
    nom = dict(zip(("xdot", "outputs", "integrands"), loop(_designed_on_plant)))
    k = list(sliding_mode.GAINS) + list(sliding_mode.K_L1) + list(sliding_mode.K_L2) + REF_GAINS
    k_code = sliding_mode.GAIN_CODE + REF_CODE
    parts = {"u": sp.Matrix([outputs["u_1"], u_2])}
    return ClosedLoop(
        name,
        list(s.state),
        [s.CODE_NAMES[x] for x in s.state],
        k,
        k_code,
        xdot,
        outputs,
        integrands,
        list(COMMON_INDICES),
        None,
        parts,
        nom,
    )
