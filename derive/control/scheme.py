"""The control scheme of Section 3 as FunctionSpecs, with the gain defaults of design.toml."""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from pvtol.contract.assumptions import DESIGN_SCHEMA, RULES

from ..emit import casadi_functions as emit
from ..mechanics import symbols as s
from . import closed_loop, loop_breaks, reference, sampled, sliding_mode


@dataclass
class ControlDerivation:
    loops: dict  # controller name -> ClosedLoop
    defaults: dict  # controller name -> list of float or None (None: computed by LQR at run time)
    # smc and smc-printed share the law and the gain symbols; smc_sliding serves both
    design: dict
    smc_sliding: tuple  # (A_eq_h, A_eq_theta)
    law_of: dict  # controller name -> the controller whose generated functions (the same law) it runs
    sampled: dict  # controller name -> sampled.SampledLoop (the emitted loops only)


_REFERENCE = [("reference", key) for key in ("sigma_1", "c_1", "sigma_2", "c_2", "A_ref")]


def gain_sources(name: str) -> list:
    """Where each entry of ``k`` of controller ``name`` comes from in design.toml.

    (table, key) or (table, key, index) for a vector entry; None for an entry
    the runtime computes (the LQR surfaces of smc).
    """
    if name == "smc":
        return [("sliding_mode", "v_1"), ("sliding_mode", "v_2")] + [None] * 8 + _REFERENCE
    if name == "smc-printed":  # the printed (56)-(57), in the state order of (A2), (A3)
        return (
            [("sliding_mode", "v_1"), ("sliding_mode", "v_2")]
            + [("sliding_mode", "K_L1_printed", i) for i in range(2)]
            + [("sliding_mode", "K_L2_printed", i) for i in range(6)]
            + _REFERENCE
        )
    loops = [(table, key) for table in ("alpha_loop", "height_loop", "flat_loop") for key in DESIGN_SCHEMA[table]]
    return loops + [("thrust", "r1_min_fraction")] + _REFERENCE


def gain_defaults(name: str, design: dict) -> list:
    """Default value of every entry of ``k`` for controller ``name``, from design.toml."""
    out = []
    for src in gain_sources(name):
        value = None if src is None else design[src[0]][src[1]]
        out.append(value[src[2]] if src is not None and len(src) == 3 else value)
    return out


def gain_rules(name: str, gain_code: list) -> list:
    """What every entry of ``k`` must satisfy: the rule of its design.toml entry (assumptions.RULES).

    Written into the manifest; the runtime checks gain overrides with them.
    The reference needs c_1 <= c_2 (gauss2mf); LQR entries need only be finite.
    """
    rules = []
    for src in gain_sources(name):
        if src is None:
            rules.append("finite")
        elif src[:2] == ("reference", "c_1"):
            rules.append(f"<= {gain_code[gain_sources(name).index(('reference', 'c_2'))]}")
        else:
            kind = DESIGN_SCHEMA[src[0]][src[1]]
            rules.append(RULES["any" if kind.startswith("vector:") else kind])
    return rules


def derive_control(md, design) -> ControlDerivation:
    loops = {
        "adrc": closed_loop.adrc(md, "inverse"),
        "adrc-printed": closed_loop.adrc(md, "printed"),
        "smc": closed_loop.smc(md),
        "smc-printed": closed_loop.smc(md, "smc-printed"),
    }
    defaults = {n: gain_defaults(n, design) for n in loops}
    # smc-printed is smc's law with other default gains: it runs smc's generated functions
    law_of = {"smc-printed": "smc"}
    if any(loops[a].xdot != loops[b].xdot or loops[a].k != loops[b].k for a, b in law_of.items()):
        raise AssertionError(f"a law of {law_of} differs from the one it shares: it cannot share its functions")
    K1 = sp.Matrix([list(sliding_mode.K_L1)])
    K2 = sp.Matrix([list(sliding_mode.K_L2)])
    sliding = (
        sliding_mode.sliding_dynamics(md.full.A_Lh, md.full.B_Lh, K1),
        sliding_mode.sliding_dynamics(md.full.A_Ltheta, md.full.B_Ltheta, K2),
    )
    sampled_loops = {n: sampled.sampled(md, loop) for n, loop in loops.items() if n not in law_of}
    return ControlDerivation(
        loops=loops, defaults=defaults, design=design, smc_sliding=sliding, law_of=law_of, sampled=sampled_loops
    )


def emitted_loops(cd) -> dict:
    """The loops that have generated functions of their own (the others run another's: ``law_of``)."""
    return {n: loop for n, loop in cd.loops.items() if n not in cd.law_of}


def code_name(controller: str) -> str:
    return controller.replace("-", "_")


def code_names(loop) -> dict:
    """Code names of every symbol of a closed loop (model symbols, states, gains)."""
    names = dict(s.CODE_NAMES)
    names.update(zip(loop.state, loop.state_code))
    names.update(zip(loop.k, loop.k_code))
    return names


def control_specs(md, cd) -> list:
    F = emit.FunctionSpec
    p_in = ("p", md.p, "plant parameters, see pvtol.parameter_names()")
    pm_in = (
        "p_model",
        [s.MODEL_OF[x] for x in md.p],
        "the controller's model of the parameters (same order as p; p_model = p: the nominal design)",
    )
    specs = []
    for name, loop in emitted_loops(cd).items():
        cn = code_name(name)
        k_in = ("k", loop.k, f"gains of {name}, see pvtol.gain_names({name!r})")
        x_in = ("x", loop.state, "closed-loop state: plant (8) then observers")
        t_in = ("t", [s.t], "time (s)")
        d_in = ("d", list(s.d), "wind amplitudes (d_x, d_y, d_alpha)")
        y = sp.Matrix([loop.outputs[k] for k in loop.outputs])
        names = code_names(loop)
        specs.append(
            F(
                f"closed_loop_{cn}",
                f"Closed loop of {closed_loop.CONTROLLERS[name]} on the nonlinear plant (3).\n"
                f"Outputs y: {', '.join(loop.outputs)}.\n"
                f"Integrands L of the indices: {', '.join(loop.index_names)}.",
                "derive/control/closed_loop.py",
                [x_in, t_in, d_in, p_in, pm_in, k_in],
                [
                    ("xdot", loop.xdot, "closed-loop state derivative"),
                    ("y", y, "signals"),
                    ("L", loop.integrands, "index integrands"),
                ],
                names,
            )
        )
        nom = loop.matched
        specs.append(
            F(
                f"closed_loop_{cn}_matched",
                f"closed_loop_{cn} with the controller designed on the plant (p_model = p), derived with\n"
                "the plant's parameter symbols alone (derive/control/closed_loop.py): the numbers of p_model = p\n"
                "bit for bit as derived before plant and model were apart. The same inputs; p_model is not\n"
                "read (the runtime calls this function only when p_model equals p).",
                "derive/control/closed_loop.py",
                [x_in, t_in, d_in, p_in, pm_in, k_in],
                [
                    ("xdot", nom["xdot"], "closed-loop state derivative"),
                    ("y", sp.Matrix([nom["outputs"][k] for k in loop.outputs]), "signals"),
                    ("L", nom["integrands"], "index integrands"),
                ],
                names,
            )
        )
        if loop.A_cl is not None:
            specs.append(
                F(
                    f"closed_loop_{cn}_linearization",
                    f"Jacobian of closed_loop_{cn} with respect to x at hover (all states zero, d = 0, y_d = 0)\n"
                    "for the controller designed on the plant (p_model = p), where hover is that zero state.",
                    "derive/control/closed_loop.py",
                    [p_in, k_in],
                    [("A_cl", loop.A_cl, "closed-loop state matrix")],
                    names,
                )
            )
            z_in = ("z", [s.x_v, s.y_v, s.alpha, s.theta], "measured positions (x_v, y_v, alpha, theta), Assumption 2")
            xo_in = ("xo", loop.parts["obs_state"], "observer states")
            u = loop.parts["u"]
            measured = {s.x_v, s.y_v, s.alpha, s.theta}
            for e in list(u) + list(loop.parts["observer_rhs"]):
                if e.free_symbols & (set(s.state) - measured):
                    raise AssertionError(f"{name}: control uses an unmeasured plant state")
            specs.append(
                F(
                    f"controller_{cn}",
                    f"Control law of {name} from the measurements: u = (u_1, u_2).",
                    "derive/control/closed_loop.py",
                    [z_in, xo_in, t_in, pm_in, k_in],
                    [("u", u, "(u_1, u_2)")],
                    names,
                )
            )
            specs.append(
                F(
                    f"observer_{cn}",
                    f"Observer dynamics of {name}: (15), (30), (44).",
                    "derive/control/closed_loop.py",
                    [z_in, xo_in, t_in, pm_in, k_in],
                    [("xo_dot", loop.parts["observer_rhs"], "observer state derivative")],
                    names,
                )
            )
            lu, lobs, lc = loop_breaks.signals(md, loop.parts["variant"])
            w_in = ("w", list(loop_breaks.W), "additive injections at (u_1, u_2, r_1delta, r_2delta)")
            specs.append(
                F(
                    f"controller_{cn}_loops",
                    f"Control law and observers of {name} with the loop-breaking points exposed\n"
                    "(derive/control/loop_breaks.py): injections w added downstream of the commands c.",
                    "derive/control/loop_breaks.py",
                    [z_in, xo_in, t_in, pm_in, k_in, w_in],
                    [
                        ("u", lu, "(u_1, u_2) received by the plant"),
                        ("xo_dot", lobs, "observer state derivative"),
                        ("c", lc, "commands at (u_1, u_2, r_1delta, r_2delta), before w"),
                    ],
                    {**names, **dict(zip(loop_breaks.W, loop_breaks.W_CODE))},
                )
            )
        else:
            specs.append(
                F(
                    f"controller_{cn}",
                    f"Control law of {name} from the full state: u = (u_1, u_2).",
                    "derive/control/sliding_mode.py",
                    [("x", s.state, "plant state"), t_in, pm_in, k_in],
                    [("u", loop.parts["u"], "(u_1, u_2)")],
                    names,
                )
            )
    specs += sampled_specs(md, cd)
    smc = cd.loops["smc"]
    specs.append(
        F(
            "smc_sliding_dynamics",
            "Equivalent-control dynamics (I - B (K B)^-1 K) A on the sliding surfaces of (A4) and (A5).",
            "derive/control/sliding_mode.py",
            [p_in, ("k", smc.k, "gains of smc or smc-printed (same layout)")],
            [
                ("A_eq_h", cd.smc_sliding[0], "on sigma_y = 0, (A2)"),
                ("A_eq_theta", cd.smc_sliding[1], "on sigma = 0, (A3)"),
            ],
            code_names(smc),
        )
    )
    return specs


def sampled_specs(md, cd) -> list:
    """The sampled-data controller of every emitted loop (derive/control/sampled.py).

    ``sampled_law_<c>``: the command, the observers' drive and the held signals at a sample;
    ``observer_matrices_<c>`` (ADRC): the observers' linear form; ``sampled_integrands_<c>``:
    the index integrands of the plant state and the input it receives.
    """
    F = emit.FunctionSpec
    pm_in = ("p_model", [s.MODEL_OF[x] for x in md.p], "the controller's model of the parameters (same order as p)")
    specs = []
    for name, sl in cd.sampled.items():
        loop, cn = cd.loops[name], code_name(name)
        names = {
            **code_names(loop),
            **dict(zip(sampled.M, sampled.M_CODE)),
            **dict(zip(sampled.NU, sampled.NU_CODE)),
            sampled.ALPHA_D_HELD: "alpha_d_held",
        }
        k_in = ("k", loop.k, f"gains of {name}, see pvtol.gain_names({name!r})")
        z_what = (
            "measured positions (x_v, y_v, alpha, theta), Assumption 2"
            if sl.xo
            else "the plant state as the controller reads it (A4)-(A5): positions, then rates"
        )
        law_in = [("z", sl.z, z_what), ("xo", sl.xo, "observer state"), ("t", [s.t], "sample time (s)"), pm_in, k_in]
        specs.append(
            F(
                f"sampled_law_{cn}",
                f"The law of {name} at a sample t_k: the command u_k, the observers' measured outputs m and\n"
                "known inputs nu, and the signals y it holds until the next sample.\n"
                f"Signals y: {', '.join(sl.outputs)}.",
                "derive/control/sampled.py",
                law_in,
                [
                    ("u", sl.u, "(u_1, u_2) commanded"),
                    ("m", sl.m, "measured outputs of the observers (e_1alpha, e_1y, F_1, F_3)"),
                    ("nu", sl.nu, "known inputs of the observers (u_2, r_1delta, v_f)"),
                    ("y", sp.Matrix([sl.outputs[n] for n in sl.outputs]), "held signals"),
                ],
                names,
            )
        )
        if sl.xo:
            specs.append(
                F(
                    f"sampled_applied_{cn}",
                    f"The known inputs nu of the observers of {name} as an applied input realizes them (the\n"
                    "applied-input observers): the torque itself, the thrust along alpha_d of (18); of the law's\n"
                    "results at the sample (sampled_law_" + cn + "), which it does not compute again.",
                    "derive/control/sampled.py",
                    [
                        ("nu", list(sampled.NU), "the law's known inputs of the observers (u_2, r_1delta, v_f)"),
                        ("u", list(sampled.U_COMMAND), "the law's command (u_1, u_2)"),
                        ("r_2delta", [sampled.R_2_COMMAND], "the law's r_2delta (its held signal r_2)"),
                        pm_in,
                        ("u_applied", list(sampled.U_APPLIED), "(u_1, u_2) the actuators deliver"),
                    ],
                    [("nu_applied", sl.applied, "known inputs of the observers (u_2, r_1delta, v_f) as applied")],
                    {
                        **names,
                        **dict(zip(sampled.U_APPLIED, sampled.U_APPLIED_CODE)),
                        **dict(zip(sampled.U_COMMAND, sampled.U_COMMAND_CODE)),
                        sampled.R_2_COMMAND: "r_2delta",
                    },
                )
            )
            specs.append(
                F(
                    f"observer_model_{cn}",
                    f"The observers of {name} split as model and correction (the current estimator):\n"
                    "xo' = A_model xo + B_known m + B_nu nu + L (m - C xo), A_o = A_model - L C, B_m = B_known + L.",
                    "derive/control/sampled.py",
                    [pm_in, k_in],
                    [
                        ("A_model", sl.A_model, "the observers' model of their chains"),
                        ("B_known", sl.B_known, "the measured outputs that drive a chain as a known input"),
                        ("L", sl.L, "the correction gains of the innovations m - C xo"),
                    ],
                    names,
                )
            )
            specs.append(
                F(
                    f"observer_matrices_{cn}",
                    f"The observers (15), (30), (44) of {name} in linear form: xo' = A_o xo + B_m m + B_nu nu.",
                    "derive/control/sampled.py",
                    [pm_in, k_in],
                    [
                        ("A_o", sl.A_o, "observer state matrix"),
                        ("B_m", sl.B_m, "input matrix of m"),
                        ("B_nu", sl.B_nu, "input matrix of nu"),
                    ],
                    names,
                )
            )
        specs.append(
            F(
                f"sampled_integrands_{cn}",
                f"Index integrands of the sampled loop of {name}: {', '.join(loop.index_names)}, of the plant state,\n"
                "the input (u_1, u_2) the plant receives and the alpha set point held from the last sample.",
                "derive/control/sampled.py",
                [
                    ("x", s.state, "plant state"),
                    ("u", list(s.u), "(u_1, u_2) received by the plant"),
                    ("t", [s.t], "time (s)"),
                    ("alpha_d", [sampled.ALPHA_D_HELD], "alpha_d held from the last sample"),
                    k_in,
                ],
                [("L", sl.integrands, "index integrands")],
                names,
            )
        )
    return specs


def manifest_entry(cd) -> dict:
    out = {}
    for name, loop in cd.loops.items():
        for gain, src in zip(loop.k_code, gain_sources(name)):
            # one name per gain: a scalar design.toml key is the gain's name (vector entries: K_L1_printed[0] -> K_L1_1)
            if src is not None and len(src) == 2 and src[1] != gain:
                raise AssertionError(
                    f"gain {gain} of {name} comes from [{src[0]}] {src[1]}: design.toml's key must be the gain's name"
                )
        out[name] = {
            "description": closed_loop.CONTROLLERS[name],
            "function": f"closed_loop_{code_name(cd.law_of.get(name, name))}",
            # the same loop designed on the plant, run when p_model equals p
            "matched_function": f"closed_loop_{code_name(cd.law_of.get(name, name))}_matched",
            "state_names": loop.state_code,
            "gain_names": loop.k_code,
            "gain_defaults": cd.defaults[name],
            "gain_rules": gain_rules(name, loop.k_code),
            "gain_sources": [None if src is None else list(src) for src in gain_sources(name)],
            "output_names": list(loop.outputs),
            "index_names": loop.index_names,
            "index_descriptions": {
                n: ({**closed_loop.COMMON_INDICES, **closed_loop.ADRC_INDICES})[n] for n in loop.index_names
            },
            "common_indices": list(closed_loop.COMMON_INDICES),
            "observer_states": len(loop.state) - len(s.state),
            # the gain that scales y_d: 0 for hover (equilibria, linearizations at hover)
            "reference_amplitude": reference.CODE_NAMES[reference.amplitude],
            "sampled": sampled_entry(cd, cd.law_of.get(name, name)),
        }
    return out


def sampled_entry(cd, law: str) -> dict:
    """The manifest's description of the sampled-data controller of ``law`` (derive/control/sampled.py)."""
    sl, cn = cd.sampled[law], code_name(law)
    return {
        "law_function": f"sampled_law_{cn}",
        "observer_matrices_function": f"observer_matrices_{cn}" if sl.xo else None,
        "integrands_function": f"sampled_integrands_{cn}",
        "reads": [s.CODE_NAMES[x] for x in sl.z],
        "observer_names": cd.loops[law].state_code[len(s.state) :],
        "m_names": sampled.M_CODE if sl.xo else [],
        "nu_names": sampled.NU_CODE if sl.xo else [],
        "output_names": list(sl.outputs),
        "patterns": _discrete_patterns(sl),
        # the applied-input observers, the bumpless start and the current estimator (sampled.py)
        "applied_function": f"sampled_applied_{cn}" if sl.xo else None,
        "observer_model_function": f"observer_model_{cn}" if sl.xo else None,
        "estimates": [list(e) for e in sl.estimates],
        "nu_inputs": list(sl.nu_inputs),
        "m_dependent": list(sl.m_dependent),
    }


def _discrete_patterns(sl) -> dict:
    """The structural non-zeros [row, column] of every discretization of the observers (sampled.py).

    ``L`` is the current estimator's discrete correction gain (one column a measured output).

    exp(A_o T) and its integrals against B_m, B_nu can be non-zero only where A_o's graph
    reaches: the pattern of (I + |A_o|)^n, times B's. The runtime and the kernels carry
    Phi, Gamma_m, Gamma_0, Gamma_1 on these patterns only.
    """
    n = len(sl.xo)
    if n == 0:
        return {"Phi": [], "Gamma_m": [], "Gamma_0": [], "Gamma_1": [], "L": []}
    reach = [[i == j or sl.A_o[i, j] != 0 for j in range(n)] for i in range(n)]
    for _ in range(n):
        reach = [[any(reach[i][l] and reach[l][j] for l in range(n)) for j in range(n)] for i in range(n)]

    def times(B):
        return [
            [r, c] for r in range(n) for c in range(B.shape[1]) if any(reach[r][l] and B[l, c] != 0 for l in range(n))
        ]

    phi = [[r, c] for r in range(n) for c in range(n) if reach[r][c]]
    # the current estimator's discrete gain: the rows that reach the estimating state or that it reaches
    gain = [[r, j] for r in range(n) for j, i in sorted(sl.estimates, key=lambda e: e[0]) if reach[r][i] or reach[i][r]]
    gain.sort()
    return {
        "Phi": phi,
        "Gamma_m": times(sl.B_m),
        "Gamma_0": times(sl.B_nu),
        "Gamma_1": times(sl.B_nu),
        "L": gain,
    }
