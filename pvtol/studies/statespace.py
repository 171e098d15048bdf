"""The linear models at hover as python-control StateSpace objects with named signals.

The matrices come from the generated functions: the symbolic linearizations
(25)-(27), (A1)-(A3) as derived, and, for the plant and the closed loops,
CasADi's automatic differentiation of ``plant_ode`` and
``controller_<c>_loops`` (derive/control/loop_breaks.py) at the hover equilibrium.
Nothing is linearized by hand here.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

if TYPE_CHECKING:  # python-control is imported where it is used (its import takes 1.6 s)
    import control
from ..contract.errors import InputError

# python-control is imported in the functions that use it: its import (scipy.signal, matplotlib) takes about
# 1.6 s, which `import pvtol` (every CLI command, every sweep worker) would pay for simulate or montecarlo too
from ..core import gains
from ..core.controllers import check

#: documented orders of the symbolic linearizations (see the generated modules' docstrings)
_REDUCED = ["x_1", "x_2", "y_1", "y_2", "theta_1", "theta_2"]
_APPENDIX_A = ["y_v", "dy_v", "alpha", "dalpha", "x_v", "dx_v", "theta", "dtheta"]
LINEARIZATIONS = {
    # name: [(A key, B key, states, inputs, paper)]
    "tangent_linearization": [("A", "B", _REDUCED, ["r_1delta", "r_2delta"], "(25)")],
    "height_subsystem": [("A_h", "B_h", ["y_1", "y_2"], ["r_1delta"], "(26)")],
    "horizontal_pendulum_subsystem": [("A_hp", "B_hp", ["x_1", "x_2", "theta_1", "theta_2"], ["r_2delta"], "(27)")],
    "full_linearization": [("A_L", "B_L", _APPENDIX_A, ["u_1delta", "u_2"], "(A1)")],
    "full_linearization_split": [
        ("A_Lh", "B_Lh", _APPENDIX_A[:2], ["u_1delta"], "(A2)"),
        ("A_Ltheta", "B_Ltheta", _APPENDIX_A[2:], ["u_2"], "(A3)"),
    ],
}
#: the measured positions z of the ADRC scheme (Assumption 2), input ``z`` of controller_<c>
MEASURED = ["x_v", "y_v", "alpha", "theta"]
#: the loop-breaking points of controller_<c>_loops (derive/control/loop_breaks.py), in the order of w and c
BREAK_POINTS = ["u_1", "u_2", "r_1delta", "r_2delta"]
WIND = ["d_x", "d_y", "d_alpha"]
#: the reference amplitude entry of k: zero at hover


def system_names(generated=None) -> list[str]:
    """The names ``statespace`` accepts.

    Parameters
    ----------
    generated : pvtol.Generated, optional
        Another generated/ directory.

    Returns
    -------
    list of str
    """
    from ..core.generated import default_generated

    gen = generated or default_generated()
    loops = [
        f"closed_loop_{c.replace('-', '_')}"
        for c in gen.controller_names()
        if f"controller_{c.replace('-', '_')}_loops" in gen.function_names()
    ]
    return list(LINEARIZATIONS) + ["plant_ode"] + loops


@dataclass
class HoverLoop:
    """The ADRC closed loop with injections at the loop-breaking points, at hover.

    Attributes
    ----------
    controller : str
    p, k : ndarray
        Parameters and gains (reference amplitude 0).
    x0 : ndarray
        The equilibrium closed-loop state (plant then observers).
    u0 : ndarray
        The plant input there, (u_1, u_2).
    c0 : ndarray
        The commands at ``BREAK_POINTS`` there.
    state_names : list of str
    rhs : casadi.Function
        (x, d, w) -> (xdot, z, c): the nonlinear closed loop with injections w.
    """

    controller: str
    p: np.ndarray
    k: np.ndarray
    x0: np.ndarray
    u0: np.ndarray
    c0: np.ndarray
    state_names: list
    rhs: ca.Function


def hover_loop(controller, parameters=None, gains_override=None, generated=None, model_parameters=None) -> HoverLoop:
    """The nonlinear ADRC closed loop with loop-breaking injections, and its hover equilibrium.

    The plant ``plant_ode`` takes the parameters ``p``; the controller and its
    observers (``controller_<c>_loops``) take the controller's model of them,
    ``p_model``. The equilibrium (no wind, zero reference, so t is irrelevant)
    is the zero state when p_model = p, else the root of the closed loop found
    by pvtol.studies.equilibrium; it is checked on this loop, not assumed.

    Parameters
    ----------
    controller : {'adrc', 'adrc-printed'}
    parameters : dict or sequence, optional
        The plant's parameters (see ``parameter_names``).
    gains_override : dict, optional
        {gain name: value} replacing entries of the default ``k``; the reference
        amplitude ``A_ref`` is 0 at hover and cannot be overridden.
    generated : pvtol.Generated, optional
        Another generated/ directory.
    model_parameters : dict or sequence, optional
        The controller's model of the parameters; default: the same as ``parameters``.

    Returns
    -------
    HoverLoop
    """
    from ..core.generated import default_generated
    from ..core.validation import resolve_model_parameters, resolve_parameters
    from .equilibrium import hover_equilibrium

    gen = generated or default_generated()
    check(gen, controller)
    tag = controller.replace("-", "_")
    if f"controller_{tag}_loops" not in gen.function_names():
        raise InputError(
            f"{controller}: no linearization at hover: its law is discontinuous (sign functions of the "
            "sliding surfaces (A4)-(A5)), so it has no Jacobian there"
            if controller.startswith("smc")
            else f"{controller}: {gen.directory} has no controller_{tag}_loops: run `make derive`"
        )
    amplitude = gen.controller(controller)["reference_amplitude"]
    if gains_override and amplitude in gains_override:
        raise InputError(
            f"gains_override: {amplitude} is 0 at hover (zero reference); "
            "it cannot be overridden in a linearization at hover"
        )
    p = resolve_parameters(gen, parameters)
    p_model = resolve_model_parameters(gen, model_parameters, p)
    k = gains.gain_vector(gen, controller, p_model, gains_override)
    info = gen.controller(controller)
    k[info["gain_names"].index(amplitude)] = 0.0
    names = list(info["state_names"])
    n_o = info["observer_states"]
    n_p = len(names) - n_o
    plant, loops = gen.load("plant_ode"), gen.load(f"controller_{tag}_loops")
    x = ca.SX.sym("x", len(names))
    d = ca.SX.sym("d", len(WIND))
    w = ca.SX.sym("w", len(BREAK_POINTS))
    z = ca.vertcat(*[x[names.index(m)] for m in MEASURED])
    xo = x[n_p:]
    out = loops(z=z, xo=xo, t=0.0, p_model=p_model, k=k, w=w)
    xdot = ca.vertcat(plant(x=x[:n_p], u=out["u"], d=d, p=p)["xdot"], out["xo_dot"])
    rhs = ca.Function(
        f"hover_loop_{tag}", [x, d, w], [xdot, z, out["c"], out["u"]], ["x", "d", "w"], ["xdot", "z", "c", "u"]
    )
    eq = hover_equilibrium(gen, controller, p, p_model, k)
    if not eq.found:
        raise InputError(f"{controller}: {eq.reason}; the hover linearization needs one")
    x0 = eq.x
    at = rhs(x=x0, d=np.zeros(len(WIND)), w=np.zeros(len(BREAK_POINTS)))
    residual = np.abs(np.array(at["xdot"], dtype=float)).max()
    if not residual < 1e-9:
        raise InputError(
            f"{controller}: the hover state is not an equilibrium of the loop with its breaking "
            f"points (|xdot| = {residual:.3g}); the hover linearization needs one"
        )
    return HoverLoop(
        controller, p, k, x0, np.array(at["u"], dtype=float).ravel(), np.array(at["c"], dtype=float).ravel(), names, rhs
    )


def _jacobians(fn: ca.Function, point: dict, wrt: list, outs: list) -> dict:
    """Numeric Jacobians d out / d wrt of ``fn`` at ``point`` by CasADi AD."""
    syms = {n: ca.SX.sym(n, fn.size1_in(n)) for n in fn.name_in()}
    res = fn.call(syms)
    jac = ca.Function(
        "hover_jacobians",
        list(syms.values()),
        [ca.jacobian(res[o], syms[i]) for o in outs for i in wrt],
        list(syms),
        [f"{o}_{i}" for o in outs for i in wrt],
    )
    val = jac.call(point)
    return {key: np.array(v, dtype=float) for key, v in val.items()}


def _closed_loop(loop: HoverLoop) -> control.StateSpace:
    import control

    point = {"x": loop.x0, "d": np.zeros(len(WIND)), "w": np.zeros(len(BREAK_POINTS))}
    J = _jacobians(loop.rhs, point, ["x", "d", "w"], ["xdot", "z", "c"])
    A = J["xdot_x"]
    B = np.hstack([J["xdot_d"], J["xdot_w"]])
    C = np.vstack([J["z_x"], J["c_x"]])
    D = np.block([[J["z_d"], J["z_w"]], [J["c_d"], J["c_w"]]])
    return control.ss(
        A,
        B,
        C,
        D,
        states=loop.state_names,
        inputs=WIND + [f"w_{b}" for b in BREAK_POINTS],
        outputs=MEASURED + BREAK_POINTS,
        name=f"closed_loop_{loop.controller.replace('-', '_')}",
    )


def hover_input(gen, p) -> np.ndarray:
    """The plant input (u_1, u_2) that holds ``plant_ode`` at rest at the zero state (Gauss-Newton on xdot)."""
    plant = gen.load("plant_ode")
    zero_x, zero_d = np.zeros(plant.size1_in("x")), np.zeros(plant.size1_in("d"))
    u = ca.SX.sym("u", plant.size1_in("u"))
    f = plant(x=zero_x, u=u, d=zero_d, p=p)["xdot"]
    step = ca.Function("step", [u], [f, ca.jacobian(f, u)])
    u0 = np.zeros(plant.size1_in("u"))
    for _ in range(3):
        r, J = (np.array(v, dtype=float) for v in step(u0))
        u0 = u0 - np.linalg.lstsq(J, r.ravel(), rcond=None)[0]
    residual = np.abs(np.array(step(u0)[0], dtype=float)).max()
    if not residual < 1e-9:
        raise InputError(
            f"plant_ode: no input holds the plant at rest at hover at these parameters (|xdot| = {residual:.3g})"
        )
    return u0


def _plant(gen, p) -> control.StateSpace:
    """plant_ode at hover: inputs are deviations from ``hover_input``."""
    import control

    n = gen.load("plant_ode").size1_in("x")
    names = gen.controller(gen.controller_names()[0])["state_names"][:n]
    point = {"x": np.zeros(n), "u": hover_input(gen, p), "d": np.zeros(len(WIND)), "p": p}
    J = _jacobians(gen.load("plant_ode"), point, ["x", "u", "d"], ["xdot"])
    C = np.eye(n)[[names.index(m) for m in MEASURED]]
    B = np.hstack([J["xdot_u"], J["xdot_d"]])
    return control.ss(
        J["xdot_x"],
        B,
        C,
        np.zeros((len(MEASURED), B.shape[1])),
        states=names,
        inputs=["u_1", "u_2"] + WIND,
        outputs=MEASURED,
        name="plant_ode",
    )


def statespace(name, parameters=None, gains_override=None, generated=None, model_parameters=None):
    """A linear model at hover as a ``control.StateSpace`` with named states, inputs and outputs.

    * ``tangent_linearization`` (25), ``height_subsystem`` (26),
      ``horizontal_pendulum_subsystem`` (27), ``full_linearization`` (A1): the
      derived matrices; outputs are the states (C = I). Inputs are deviations
      from hover (r_1delta, r_2delta; u_1delta = u_1 - g (m_v + m_p), u_2).
    * ``full_linearization_split``: the tuple ((A2), (A3)) of two systems.
    * ``plant_ode``: the plant (3) by CasADi AD at hover; inputs (u_1, u_2) as
      deviations from hover and (d_x, d_y, d_alpha); outputs the measured
      positions (x_v, y_v, alpha, theta).
    * ``closed_loop_<c>`` (``adrc``, ``adrc_printed``): plant and observers at
      their hover equilibrium (the zero state when ``model_parameters`` equals
      ``parameters``, else found by Newton's method), by AD of ``plant_ode`` and
      ``controller_<c>_loops``; states named as in ``gen.controller(c)['state_names']``;
      inputs the wind (d_x, d_y, d_alpha) and the injections w_u_1, w_u_2,
      w_r_1delta, w_r_2delta at the loop-breaking points (derive/control/loop_breaks.py);
      outputs the measured positions and the controller's commands u_1, u_2,
      r_1delta, r_2delta there (deviations from hover, before the injection).
      At p_model = p its A is the Jacobian ``closed_loop_<c>_linearization``.

    The sliding-mode loops have no linearization (discontinuous law): a ValueError says so.

    Parameters
    ----------
    name : str
        One of ``system_names()``.
    parameters : dict or sequence, optional
        Model parameters (see ``parameter_names``); defaults from assumptions.toml.
    gains_override : dict, optional
        {gain name: value} replacing entries of the default ``k`` (closed loops only).
    generated : pvtol.Generated, optional
        Another generated/ directory.
    model_parameters : dict or sequence, optional
        The controller's model of the parameters (closed loops only); default:
        the same as ``parameters``.

    Returns
    -------
    control.StateSpace or tuple of control.StateSpace
    """
    import control

    from ..core.generated import default_generated
    from ..core.validation import resolve_parameters

    gen = generated or default_generated()
    if isinstance(name, str) and name.startswith("closed_loop_"):
        controller = name[len("closed_loop_") :].replace("_", "-")
        if controller not in gen.controller_names():
            raise InputError(f"unknown system {name!r}; allowed: {', '.join(system_names(gen))}")
        return _closed_loop(hover_loop(controller, parameters, gains_override, gen, model_parameters))
    if gains_override:
        raise InputError(f"gains_override applies to the closed loops only, not to {name!r}")
    if model_parameters is not None:
        raise InputError(f"model_parameters applies to the closed loops only, not to {name!r} (a model of the plant)")
    p = resolve_parameters(gen, parameters)
    if name == "plant_ode":
        return _plant(gen, p)
    if name not in LINEARIZATIONS:
        raise InputError(f"unknown system {name!r}; allowed: {', '.join(system_names(gen))}")
    out = gen.load(name)(p=p)
    systems = []
    for a, b, states, inputs, paper in LINEARIZATIONS[name]:
        A, B = np.array(out[a], dtype=float), np.array(out[b], dtype=float)
        n = A.shape[0]
        label = name if len(LINEARIZATIONS[name]) == 1 else f"{name}_{paper.strip('()')}"
        systems.append(
            control.ss(
                A,
                B,
                np.eye(n),
                np.zeros((n, B.shape[1])),
                states=states,
                inputs=inputs,
                outputs=list(states),
                name=label,
            )
        )
    return systems[0] if len(systems) == 1 else tuple(systems)
