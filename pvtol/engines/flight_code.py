"""Flight code: the sampled controller as a self-contained C99 library (``pvtol export``).

The library is C that CasADi's code generator writes from the very functions the
simulation's sampled step evaluates: ``controller_step`` of pvtol/contract/sampled.py
(the law, the measurement quantization and the discrete observers, ``_sample``) and the
generated ``observer_matrices_<c>`` (A_o, B_m, B_nu of the model parameters and the
gains), wrapped by the templates of pvtol/engines/templates/flight/. Only the bodies of
CasADi's functions are kept (its exported boilerplate, sparsity arrays and calling
convention are dropped); they read no work array, so that a step needs only its
locals. The wrapper keeps the whole state in a caller-owned struct: no heap, no
mutable global or static state, nothing but ``<math.h>``.

``init`` computes the discrete observer from the parameter struct, in C, with the
operations of ``pvtol.core.implementation.discrete_observer`` (forward Euler:
Phi = I + T A entry by entry, Gamma_m = T B_m, Gamma_0 = (T - delay) B_nu,
Gamma_1 = delay B_nu), so that retuning a gain or a model parameter needs no
regeneration, and a double-precision build computes the simulation's bits. It computes
only the entries of A_o, B_m, B_nu on the manifest's patterns, written where Phi and the
Gammas go in the coefficients and scaled there in place: no dense matrix on its stack.

The zero-order hold (``discretization="zoh"``): init computes the exponentials of the
augmented matrices [[A, I], [0, 0]] tau (tau = T, T - delay, delay) itself, block by block over
the observer's diagonal blocks (``implementation.observer_blocks``), by scaling and squaring a
degree-14 Taylor series (the template's ``phi_psi``): deterministic, no heap. The simulation's
discrete_observer runs the same algorithm in numpy (pvtol.core.exponential, on [[A, B], [0, 0]]
with BLAS products), in another operation order, so the coefficients agree to the exponential's
conditioning (tests/test_flight_code.py states the tolerance), not bit for bit.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import casadi as ca
import numpy as np

from ..contract import sampled
from ..contract.errors import InputError
from ..contract.templates import CTemplate
from ..core import gains as gains_mod
from ..core import implementation as implementation_model
from ..core.options import options
from ..core.scenario import reference_gains
from ..core.units import UNITS
from ..core.validation import check_generated, resolve_model_parameters, resolve_parameters
from .vm import sampled_parts

#: the precisions of the exported C: its real type
PRECISIONS = {"double": "double", "single": "float"}
#: the discretizations the exported init computes (the zero-order hold by its own matrix exponential, in C)
EXPORTABLE_DISCRETIZATIONS = ("forward-euler", "zoh")
#: CasADi's helpers the law's C may call, as the library defines them: (C99 body, math.h functions it calls)
_HELPERS = {
    "casadi_sq": ("return x*x;", ()),
    "casadi_fmin": ("return fmin(x, y);", ("fmin",)),
    "casadi_fmax": ("return fmax(x, y);", ("fmax",)),
    "casadi_sign": ("return x<0 ? -1 : x>0 ? 1 : x;", ()),
    "casadi_fabs": ("return fabs(x);", ("fabs",)),
}
_HELPER_ARGS = {"casadi_sq": 1, "casadi_sign": 1, "casadi_fmin": 2, "casadi_fmax": 2, "casadi_fabs": 1}
#: the <math.h> functions the generated bodies may call; their float versions end in f
MATH_FUNCTIONS = (
    "sin",
    "cos",
    "tan",
    "asin",
    "acos",
    "atan",
    "atan2",
    "sinh",
    "cosh",
    "tanh",
    "exp",
    "log",
    "sqrt",
    "pow",
    "floor",
    "ceil",
    "fabs",
    "fmin",
    "fmax",
    "fmod",
    "erf",
    "log1p",
    "expm1",
    "hypot",
)
#: the rows of the implementation vector q the controller reads (the actuator entries are the plant's)
CONTROLLER_Q = (
    "Phi",
    "Gamma_m",
    "Gamma_0",
    "Gamma_1",
    "L",
    "quantization",
    "observer_applied",
    "observer_measured_start",
    "model_u1_min",
    "model_u1_max",
    "model_u2_max",
    "model_rotors",
    "model_mixer",
    "model_moment_arm",
    "model_f_max",
    "model_lagged",
    "model_lag",
)
#: the controller's rows of q that init writes from the parameter struct, contiguous in this order
CHOICE_Q = CONTROLLER_Q[6:]
#: the build flags the library is verified with (tests/test_flight_code.py)
WARNING_FLAGS = ("-std=c99", "-Wall", "-Wextra", "-Wpedantic", "-Werror", "-Wshadow")
#: no FMA contraction: each operation rounds as in the simulation
MATH_FLAGS = ("-ffp-contract=off",)

_TEMPLATES = "templates/flight"


@dataclass(frozen=True)
class Export:
    """What ``export`` wrote: the files, and the numbers a software-in-the-loop run needs.

    Attributes
    ----------
    directory : Path
        The output directory.
    files : dict
        {role: Path} of the header, the source, the interface document, the example, the metadata.
    meta : dict
        The contents of pvtol_<c>.json: sizes, names, defaults, precision, sample period.
    """

    directory: Path
    files: dict
    meta: dict


def c_name(controller: str) -> str:
    """The C identifier stem of a controller: 'adrc-printed' -> 'adrc_printed'."""
    return re.sub(r"[^0-9A-Za-z_]", "_", controller)


def exportable(gen, controller: str):
    """None where ``controller`` can be exported, else the reason it cannot (a sentence)."""
    names = gen.controller_names()
    if controller not in names:
        return f"controller = {controller!r}; allowed: {', '.join(names)}"
    entry = gen.controller(controller).get("sampled")
    if not entry:
        return f"{controller} has no sampled law in generated/manifest.json (nothing to run at the samples)"
    return None


def _literal(value: float, real: str, allow_inf: bool = False) -> str:
    """A C literal that reads back as exactly ``value`` (rounded to float in single precision); with
    ``allow_inf`` an infinity is math.h's INFINITY (a limit that is none)."""
    v = float(np.float32(value)) if real == "float" else float(value)
    if allow_inf and math.isinf(v):
        return "INFINITY" if v > 0 else "-INFINITY"
    if not math.isfinite(v):
        raise InputError(f"cannot write {value!r} as a C literal of the exported defaults: not finite")
    text = repr(v)
    if "e" not in text and "." not in text:
        text += ".0"
    return text + ("f" if real == "float" else "")


def _body(fn: ca.Function, real: str, prefix: str) -> tuple:
    """(C body of ``fn``, math.h functions called, helpers used): CasADi's code of fn without its boilerplate.

    In single precision every literal becomes a float literal and every math function its float
    version, so that nothing is promoted to double (-Wdouble-promotion).
    """
    cg = ca.CodeGenerator(f"{prefix}tmp.c", {"casadi_real": real, "with_header": False})
    cg.add(fn)
    code = cg.dump()
    m = re.search(
        r"static int casadi_f0\(const casadi_real\*\* arg, casadi_real\*\* res, casadi_int\* iw, "
        r"casadi_real\* w, int mem\) \{\n(.*?)\n  return 0;\n\}\n",
        code,
        re.S,
    )
    if m is None:
        raise AssertionError(f"CasADi's C of {fn.name()} does not have the expected form (casadi_f0)")
    body = m.group(1)
    if re.search(r"\b(iw|w|mem)\b", body) or re.search(r"\bcasadi_f\d", body):
        raise AssertionError(f"CasADi's C of {fn.name()} uses work arrays or calls: the export keeps locals only")
    helpers = sorted(set(re.findall(r"\b(casadi_\w+)\(", body)))
    unknown = [h for h in helpers if h not in _HELPERS]
    if unknown:
        raise AssertionError(f"CasADi's C of {fn.name()} calls {unknown}, which the export does not define")
    calls = set(re.findall(r"\b([a-z][a-z0-9]*)\(", body)) - {"if"}
    unknown = sorted(calls - set(MATH_FUNCTIONS))
    if unknown:
        raise AssertionError(f"CasADi's C of {fn.name()} calls {unknown}, not in the export's list of math functions")
    used = set(calls)
    for h in helpers:
        used.update(_HELPERS[h][1])
    if real == "float":
        body = re.sub(r"(?<![\w.])((?:\d+\.\d*|\.\d+)(?:[eE][+-]?\d+)?|\d+[eE][+-]?\d+)(?![\w.])", r"\1f", body)
        body = re.sub(r"\b(" + "|".join(MATH_FUNCTIONS) + r")\(", r"\1f(", body)
    body = body.replace("casadi_real", f"{prefix}real")
    body = re.sub(r"\bcasadi_(\w+)\(", rf"{prefix}\1(", body)
    return body, used, helpers


def _helper_code(helpers, real: str, prefix: str) -> str:
    out = []
    for h in helpers:
        code, _ = _HELPERS[h]
        if real == "float":
            code = re.sub(r"\b(fmin|fmax|fabs)\(", r"\1f(", code)
        args = "x" if _HELPER_ARGS[h] == 1 else "x, y"
        params = ", ".join(f"{prefix}real {a}" for a in args.split(", "))
        out.append(f"static {prefix}real {prefix}{h[len('casadi_') :]}({params}) {{ {code} }}")
    return "\n".join(out)


def _current_matrices(gen, entry) -> ca.Function:
    """(p_model, k) -> (A_model, B_known, B_nu): what the current estimator discretizes (the observers' model,
    pvtol.core.implementation.discrete_matrices), in the form of ``observer_matrices_<c>``."""
    om, model = gen.load(entry["observer_matrices_function"]), gen.load(entry["observer_model_function"])
    pm, k = ca.SX.sym("p_model", om.size1_in(0)), ca.SX.sym("k", om.size1_in(1))
    mats, split = om(p_model=pm, k=k), model(p_model=pm, k=k)
    return ca.Function(
        om.name() + "_current",
        [pm, k],
        [split["A_model"], split["B_known"], mats["B_nu"]],
        ["p_model", "k"],
        ["A_o", "B_m", "B_nu"],
    )


def _observer_entries(om: ca.Function, pat: dict, prefix: str) -> ca.Function:
    """(p_model, k) -> the entries of A_o, B_m, B_nu on the patterns of Phi, Gamma_m, Gamma_0, Gamma_1.

    One output row of kq's order per pattern entry (the same expressions as ``om``'s, so the same
    bits), so that init writes them into the coefficients in place: no dense temporaries on its stack.
    With the current estimator ``om`` gives the observers' model instead (``_current_matrices``).
    """
    args = [ca.SX.sym(om.name_in(i), om.sparsity_in(i)) for i in range(om.n_in())]
    A, Bm, Bnu = om(*args)
    rows = (
        [A[r, c] for r, c in pat["Phi"]]
        + [Bm[r, c] for r, c in pat["Gamma_m"]]
        + [Bnu[r, c] for r, c in pat["Gamma_0"]]
        + [Bnu[r, c] for r, c in pat["Gamma_1"]]
    )
    return ca.Function(f"{prefix}observer_entries", args, [ca.vertcat(*rows)])


#: CasADi's instructions that are no arithmetic: reading inputs, writing outputs, constants
_NOT_OPERATIONS = ("input", "output", "const", "parameter")


def operation_counts(fn: ca.Function) -> dict:
    """{operation: count} of the arithmetic of an SX function (its generated C: one operation a line).

    CasADi's names: add, sub, mul, div, neg, sq; comparisons (lt, le, eq, not, ...); if_else_zero (a
    select); the math functions (sin, floor, fmin, ...); and "total". Inputs, outputs and constants are
    not counted.
    """
    names = {getattr(ca, n): n[3:].lower() for n in dir(ca) if n.startswith("OP_")}
    counts = {}
    for i in range(fn.n_instructions()):
        name = names.get(fn.instruction_id(i), "other")
        if name not in _NOT_OPERATIONS:
            counts[name] = counts.get(name, 0) + 1
    counts = dict(sorted(counts.items(), key=lambda kv: (-kv[1], kv[0])))
    counts["total"] = sum(counts.values())
    return counts


def _controller_reads(parts, fn) -> list:
    """The names of the q rows controller_step reads (its k input after the gains)."""
    layout = sampled.q_layout(parts.entry)
    k_sym = ca.SX.sym("k_probe", fn.size1_in("k"))
    args = [ca.SX.sym(f"a{i}", fn.size1_in(i)) for i in range(fn.n_in())]
    args[fn.index_in("k")] = k_sym
    out = ca.vertcat(*fn(*args))
    dep = np.array(ca.DM(ca.jacobian(out, k_sym).sparsity(), 1)).sum(axis=0) > 0
    read, i = [], parts.n_k
    for name, n in layout:
        if n and dep[i : i + n].any():
            read.append(name)
        i += n
    return read


def _fill(template: str, **values) -> str:
    """The flight template ``template`` (in engines/templates/flight/) filled with ``values``, every one used."""
    return CTemplate.read(resources.files(__package__).joinpath(_TEMPLATES, template)).fill(**values)


def _array(values, real) -> str:
    return "{" + ", ".join(_literal(v, real) for v in values) + "}"


def _comment_list(names, units=True) -> str:
    return "\n".join(
        f" *   [{i}] {n}" + (f" ({UNITS[n]})" if units and n in UNITS else "") for i, n in enumerate(names)
    )


def export(
    controller="adrc",
    sample_period=None,
    out="flight",
    *,
    implementation=None,
    scenario=None,
    precision="double",
    gains_override=None,
    model_parameters=None,
    generated=None,
    **shorthand,
) -> Export:
    """Write the sampled controller as a self-contained C99 library (the flight code of issue 25).

    Writes ``out/pvtol_<c>.h``, ``out/pvtol_<c>.c`` (``<c>``: the controller's name with ``-``
    as ``_``), ``out/pvtol_<c>.md`` (the interface: inputs, outputs, order, units, sign
    conventions, sample period, assumptions), ``out/example_<c>.c`` (a minimal flight loop)
    and ``out/pvtol_<c>.json`` (the numbers of the interface, for software-in-the-loop tests).
    The step computes what ``pvtol.simulate(..., sample_period=T_s)`` computes at each
    sample (pvtol/contract/sampled.py ``controller_step``; the law of (16), (31), (46) with
    the discrete observers of (15), (30), (44), or the sliding mode (A4)-(A5)).

    Parameters
    ----------
    controller : str
        One of the manifest's controllers (``pvtol.controller_names()``).
    sample_period : float
        T_s (s) of the defaults in the parameter struct (> 0), a shorthand of
        ``implementation.sample_period``; the implementation (default ``[implementation]`` of
        design.toml) must give one. Overridable at init.
    out : str or Path
        Output directory (created).
    implementation : pvtol.Implementation, optional
        What the controller implements: the sample period, the discrete observer init
        computes (``discretization``: 'zoh' by the library's own matrix exponential, not the
        simulation's bits: within the exponential's conditioning), the computation delay and
        the quantization steps it rounds its measurements to, and the controller's own choices
        (``observer_input`` with its actuator model ``controller_limits``, ``controller_actuator_lag``;
        ``observer_start``; ``estimator``: the current estimator's gain computed here, for these
        gains and this period; ``actuators`` and ``mixer``, which its model of the rotors follows). The
        noise, lags and limits are the plant's and its sensors': the flight code holds none of them,
        only its own model of the actuators.
    scenario : pvtol.Scenario, optional
        Its reference y_d (``HeightProfile``) gives the reference gains of the defaults; the rest
        of a scenario (horizon, dt, wind) is the simulation's.
    precision : {'double', 'single'}
        The real type of the library (double or float).
    gains_override : dict, optional
        {gain name: value} replacing design.toml's gains in the defaults (e.g. a gains file
        read by ``pvtol.load_gains``); each checked against its rule.
    model_parameters : dict or sequence, optional
        The controller's model of the plant in the defaults; default assumptions.toml's.
    generated : pvtol.Generated, optional
        Another generated/ directory.
    **shorthand
        The implementation's fields loose (``discretization``, ``delay``, ``quantization``, ...).

    Returns
    -------
    Export

    Raises
    ------
    ValueError
        For an unknown controller, precision or discretization, no or a
        bad sample period or delay, a bad gain, model parameter or quantization step.
    """
    from ..core.generated import default_generated

    gen = check_generated(generated) or default_generated()
    why = exportable(gen, controller)
    if why:
        raise InputError(why)
    if precision not in PRECISIONS:
        raise InputError(f"precision = {precision!r}; allowed: {', '.join(map(repr, PRECISIONS))}")
    real = PRECISIONS[precision]
    # no RK4 grid: the flight computer's period is any T_s > 0 (the simulation checks its own dt against it)
    _, impl = options(
        gen,
        scenario,
        implementation,
        {**shorthand, "sample_period": sample_period},
        "export",
        simulated=False,
        allowed=implementation_model.KEYWORDS,
    )
    if impl.sample_period is None:
        raise InputError(
            "sample_period: none given, and the implementation (design.toml's [implementation] by "
            "default) has none (the continuous loop); the flight code runs at a sample period: give "
            "one, e.g. 0.01"
        )
    if impl.discretization not in EXPORTABLE_DISCRETIZATIONS:
        raise InputError(
            f"discretization = {impl.discretization!r} cannot be exported; allowed: "
            + ", ".join(map(repr, EXPORTABLE_DISCRETIZATIONS))
        )
    pm = resolve_model_parameters(gen, model_parameters, resolve_parameters(gen, None))
    k = gains_mod.gain_vector(gen, controller, pm, reference_gains(scenario, gains_override))
    info = gen.controller(controller)
    parts = sampled_parts(gen, controller)
    entry = parts.entry
    cn = c_name(controller)
    P = f"pvtol_{cn}_"
    U = P.upper()
    fn = sampled.controller_step(parts, f"{P}law")
    reads = _controller_reads(parts, fn)
    if not set(reads) <= set(CONTROLLER_Q):
        raise AssertionError(f"controller_step of {controller} reads {reads} of q; the export fills {CONTROLLER_Q}")
    law_body, law_math, law_helpers = _body(fn, real, P)
    has_obs = parts.n_o > 0
    om_body, om_math, om_helpers, entries = ("", set(), [], None)
    if has_obs:
        om = (
            _current_matrices(gen, entry)
            if impl.estimator == "current"
            else gen.load(entry["observer_matrices_function"])
        )
        shapes = [om.size_out(i) for i in range(om.n_out())]
        if shapes != [(parts.n_o, parts.n_o), (parts.n_o, parts.n_m), (parts.n_o, parts.n_nu)] or any(
            om.sparsity_out(i).nnz() != r * c for i, (r, c) in enumerate(shapes)
        ):
            raise AssertionError(f"{om.name()} does not give dense A_o, B_m, B_nu of the observer's sizes")
        entries = _observer_entries(om, entry["patterns"], P)
        om_body, om_math, om_helpers = _body(entries, real, P)
    math_used = sorted(law_math | om_math)
    helpers = sorted(set(law_helpers) | set(om_helpers))
    q_names = [n for n, _ in sampled.q_layout(entry)]
    n_kq = parts.n_k + sampled.q_size(entry)
    offsets, i = {}, parts.n_k
    for name, n in sampled.q_layout(entry):
        offsets[name] = i
        i += n
    z_names = list(entry["reads"])
    y_names = list(entry["output_names"])
    pm_names = list(gen.parameter_names())
    if len(pm_names) != fn.size1_in("p_model"):
        raise AssertionError("the law's p_model has not the manifest's parameters")
    pat = entry["patterns"]
    if has_obs and (
        [offsets[n] for n in ("Gamma_m", "Gamma_0", "Gamma_1")]
        != [
            offsets["Phi"] + len(pat["Phi"]),
            offsets["Phi"] + len(pat["Phi"]) + len(pat["Gamma_m"]),
            offsets["Phi"] + len(pat["Phi"]) + len(pat["Gamma_m"]) + len(pat["Gamma_0"]),
        ]
        or om.size1_in(1) > parts.n_k
    ):
        raise AssertionError(
            "the discrete observer's rows of q are not contiguous (Phi, Gamma_m, Gamma_0, "
            "Gamma_1), or the observer matrices read more than the gains: init writes them in place"
        )
    sizes = dict(sampled.q_layout(entry))
    if [offsets[n] for n in CHOICE_Q] != list(
        offsets[CHOICE_Q[0]] + np.cumsum([0] + [sizes[n] for n in CHOICE_Q[:-1]])
    ):
        raise AssertionError(f"the controller's rows of q {CHOICE_Q} are not contiguous: init writes them in order")
    # the controller's own numbers: its actuator model and the current estimator's gain, as the simulation's q
    box = impl.model_limits
    model_lag = [
        list(implementation_model.lag_model(v, impl.sample_period, impl.delay)) for v in impl.controller_actuator_lag
    ]
    n_l = len(entry["patterns"]["L"])
    gain_l = [0.0] * n_l
    if has_obs and impl.estimator == "current":
        L = implementation_model.discrete_matrices(gen, controller, pm, k, impl)["L"]
        gain_l = [float(L[r, c]) for r, c in entry["patterns"]["L"]]

    blocks = [rows.tolist() for rows, _ in implementation_model.observer_blocks(gen, controller)] if has_obs else [[0]]
    starts = np.cumsum([0] + [len(b) for b in blocks]).tolist()

    def pattern_array(key):
        return ", ".join(f"{r}, {c}" for r, c in pat[key]) or "0"

    defaults = {
        "k": k.tolist(),
        "p_model": pm.tolist(),
        "sample_period": impl.sample_period,
        "delay": impl.delay,
        "quantization": [impl.quantization[c] for c in implementation_model.CHANNELS],
        "observer_applied": int(impl.observer_input == "applied"),
        "observer_measured_start": int(impl.observer_start == "measured"),
        "model_limits": [box[key] for key in ("u1_min", "u1_max", "u2_max")],
        "rotors": int(impl.actuators == "rotors"),
        "mixer": list(sampled.MIXER_FLAGS).index(impl.mixer),
        "moment_arm": implementation_model.moment_arm(gen),
        "f_max": box["f_max"],
        "actuators": impl.actuators,
        "mixer_name": impl.mixer,
        "model_lagged": [int(v > 0) for v in impl.controller_actuator_lag],
        "model_lag": model_lag[0] + model_lag[1],
        "current_gain": gain_l,
        # what a replay needs to rebuild the controller's Implementation (pvtol.sil)
        "discretization": impl.discretization,
        "observer_input": impl.observer_input,
        "observer_start": impl.observer_start,
        "estimator": impl.estimator,
        "controller_actuator_lag": list(impl.controller_actuator_lag),
    }
    macros = "\n".join(
        [f"#define {U}K_{n.upper()} {i}" for i, n in enumerate(info["gain_names"])]
        + [f"#define {U}P_{n.upper()} {i}" for i, n in enumerate(pm_names)]
        + [f"#define {U}Z_{n.upper()} {i}" for i, n in enumerate(z_names)]
        + [f"#define {U}Y_{n.upper()} {i}" for i, n in enumerate(y_names)]
        + [f"#define {U}XO_{n.upper()} {i}" for i, n in enumerate(entry["observer_names"])]
    )
    # each template's values, every one of them used (CTemplate.fill): those of all three, of the header and the
    # source both, of the header, of the source
    names = dict(P=P, U=U, c=cn, controller=controller)
    both = dict(
        casadi=ca.__version__,
        n_o=parts.n_o,
        n_o_arr=max(parts.n_o, 1),
        n_nu_arr=max(parts.n_nu, 1),
        n_a_arr=max(parts.n_a, 1),
    )
    header = dict(
        real=real,
        precision=precision,
        manifest=gen.manifest.get("manifest_sha256", "")[:16],
        n_k=parts.n_k,
        n_pm=len(pm_names),
        n_z=parts.n_z,
        n_y=parts.n_y,
        n_nu=parts.n_nu,
        n_a=parts.n_a,
        n_l=n_l,
        n_l_arr=max(n_l, 1),
        current=int(impl.estimator == "current"),
        n_kq=n_kq,
        discretization=impl.discretization,
        math_list=", ".join(math_used) or "none",
        sample_period=repr(impl.sample_period),
        delay=repr(impl.delay),
        macros=macros,
        gain_list=_comment_list(info["gain_names"]),
        pm_list=_comment_list(pm_names),
        z_list=_comment_list(z_names),
        y_list=_comment_list(y_names),
        xo_list=_comment_list(entry["observer_names"]) or " *   (none: this law has no observer)",
        n_channels=len(implementation_model.CHANNELS),
    )
    source = dict(
        n_m=parts.n_m,
        has_obs=int(has_obs),
        helpers=_helper_code(helpers, real, P),
        law_body=law_body,
        om_body=om_body or "  (void)arg; (void)res;",
        d_k=_array(k, real),
        d_pm=_array(pm, real),
        d_T=_literal(impl.sample_period, real),
        d_delay=_literal(impl.delay, real),
        d_quant=_array(defaults["quantization"], real),
        d_applied=str(defaults["observer_applied"]),
        d_start=str(defaults["observer_measured_start"]),
        d_mlim="{" + ", ".join(_literal(v, real, allow_inf=True) for v in defaults["model_limits"]) + "}",
        d_rotors=str(defaults["rotors"]),
        d_mixer=str(defaults["mixer"]),
        d_arm=_literal(defaults["moment_arm"], real),
        d_fmax=_literal(defaults["f_max"], real, allow_inf=True),
        d_mlagged="{" + ", ".join(map(str, defaults["model_lagged"])) + "}",
        d_mlag=_array(defaults["model_lag"], real),
        d_gain=_array(gain_l or [0.0], real),
        off_choices=offsets[CHOICE_Q[0]],
        off_gain=offsets["L"],
        n_phi=len(pat["Phi"]),
        n_gm=len(pat["Gamma_m"]),
        n_g0=len(pat["Gamma_0"]),
        n_g1=len(pat["Gamma_1"]),
        pat_phi=pattern_array("Phi"),
        pat_gm=pattern_array("Gamma_m"),
        pat_g0=pattern_array("Gamma_0"),
        pat_g1=pattern_array("Gamma_1"),
        off_phi=offsets["Phi"],
        off_quant=offsets["quantization"],
        zoh=int(impl.discretization == "zoh"),
        nb_max=max(len(b) for b in blocks),
        n_blocks=len(blocks),
        blk=", ".join(str(i) for b in blocks for i in b),
        blk_start=", ".join(map(str, starts)),
    )
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    files = {
        "header": out / f"pvtol_{cn}.h",
        "source": out / f"pvtol_{cn}.c",
        "interface": out / f"pvtol_{cn}.md",
        "example": out / f"example_{cn}.c",
        "meta": out / f"pvtol_{cn}.json",
    }
    files["header"].write_text(_fill("flight.in.h", **names, **both, **header))
    files["source"].write_text(_fill("flight.in.c", **names, **both, **source))
    files["example"].write_text(_fill("example.in.c", **names))
    meta = {
        "controller": controller,
        "c_name": cn,
        "prefix": P,
        "precision": precision,
        "real": real,
        "discretization": impl.discretization,
        "estimator": impl.estimator,
        "defaults": defaults,
        "gain_names": list(info["gain_names"]),
        "model_parameter_names": pm_names,
        "measurement_names": z_names,
        "signal_names": y_names,
        "observer_names": list(entry["observer_names"]),
        "nu_names": list(entry["nu_names"]),
        "sizes": {
            "k": parts.n_k,
            "p_model": len(pm_names),
            "z": parts.n_z,
            "y": parts.n_y,
            "xo": parts.n_o,
            "nu": parts.n_nu,
            "model": parts.n_a,
            "L": n_l,
            "kq": n_kq,
        },
        "q_layout": [[n, c] for n, c in sampled.q_layout(entry)],
        "math_functions": math_used,
        "operations": {
            "step": operation_counts(fn),
            "init_observer": operation_counts(entries) if has_obs else {"total": 0},
        },
        "manifest_sha256": gen.manifest.get("manifest_sha256"),
    }
    files["meta"].write_text(json.dumps(meta, indent=1) + "\n")
    files["interface"].write_text(_interface(meta, impl, entry, q_names))
    return Export(out, files, meta)


def build_library(directory, meta: dict, out_dir) -> Path:
    """The shared library of the export in ``directory`` (its ``meta``, pvtol_<c>.json), compiled into
    ``out_dir`` with the documented flags (WARNING_FLAGS, MATH_FLAGS, -O2): what a software-in-the-loop
    run loads (pvtol.sil). Raises CompilerUnavailable without a C compiler or where the build fails."""
    import subprocess

    from .toolchain import CompilerUnavailable, compiler

    src = Path(directory) / f"pvtol_{meta['c_name']}.c"
    if not src.is_file():
        raise InputError(f"{directory}: no {src.name} (the export's source); export again with pvtol export")
    lib = Path(out_dir) / f"libpvtol_{meta['c_name']}.so"
    cmd = [compiler(), *WARNING_FLAGS, *MATH_FLAGS, "-O2", "-shared", "-fPIC", str(src), "-o", str(lib), "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise CompilerUnavailable(f"building {src} failed: {proc.stderr.strip()[:500]}")
    return lib


def _unit(name: str) -> str:
    return UNITS.get(name, "–")


def _interface(meta: dict, impl, entry, q_names) -> str:
    """The interface document (Markdown) of one export."""
    c, P = meta["controller"], meta["prefix"]
    full_state = meta["sizes"]["z"] > len(implementation_model.CHANNELS)
    rows = "\n".join(f"| {i} | `{n}` | {_unit(n)} |" for i, n in enumerate(meta["measurement_names"]))
    ys = "\n".join(f"| {i} | `{n}` | {_unit(n)} |" for i, n in enumerate(meta["signal_names"]))
    gains_rows = "\n".join(
        f"| {i} | `{n}` | {v!r} | {_unit(n)} |"
        for i, (n, v) in enumerate(zip(meta["gain_names"], meta["defaults"]["k"]))
    )
    pm_rows = "\n".join(
        f"| {i} | `{n}` | {v!r} | {_unit(n)} |"
        for i, (n, v) in enumerate(zip(meta["model_parameter_names"], meta["defaults"]["p_model"]))
    )
    xo = ", ".join(f"`{n}`" for n in meta["observer_names"]) or "none (the sliding mode has no observer)"
    zoh_note = (
        "- The zero-order hold: init computes its matrix exponentials itself (scaling and squaring of a "
        "Taylor series,\n  block by block), so its coefficients agree with the simulation's to the "
        "exponential's\n  conditioning, not bit for bit (docs/implementing.md).\n"
        if meta["discretization"] == "zoh" and meta["sizes"]["xo"]
        else ""
    )
    meas = (
        "the **full plant state** (the sliding-mode law (A4)-(A5) reads positions and velocities; "
        "noise and quantization apply to the first four)"
        if full_state
        else "the four measured positions"
    )
    return f"""# `{P}*`: the sampled `{c}` controller ({meta["precision"]} precision)

Generated by `pvtol export` from the symbolic design (pvtol/contract/sampled.py
`controller_step`, CasADi {ca.__version__}); the same operations as
`pvtol.simulate(..., sample_period=T_s)` at each sample.

## Calls
- `int {P}init({P}controller *ctl, const {P}params *params)`: checks the parameters,
  computes the discrete observer ({meta["discretization"]}) and resets the state; 0 on success,
  a negative `{P.upper()}E_*` code naming the bad parameter otherwise (the state is then unusable).
  `&{P}default_params` holds the exported defaults; copy it, change entries, pass the copy.
- `void {P}reset({P}controller *ctl)`: back to the first sample (observer state 0, no earlier input).
- `void {P}step({P}controller *ctl, {P}real t, const {P}real z[{P.upper()}N_Z], {P}output *out)`:
  one sample at time `t` (s, on the reference's clock: t = k T_s at sample k, t = 0 at the first).
  Call it once per period, read the inputs at the sample, apply `out->u` at once (or after the
  computation delay the defaults assume, {impl.delay!r} s).

Everything lives in the caller's `{P}controller`: no heap, no global or static mutable state;
several instances run side by side. It needs `<math.h>` only ({", ".join(meta["math_functions"]) or "none"}).

## Inputs z, in this order ({meas})
| index | name | unit |
|---|---|---|
{rows}

SI units; positions of the vehicle's centre of mass (x_v to the right, y_v up), angles in rad
counter-clockwise from the vertical (alpha: the vehicle's roll; theta: the pendulum).

## Outputs
`out->u[0]` = u_1 (N, the total thrust f_1 + f_2), `out->u[1]` = u_2 (N m, the torque about the
centre of mass). The controller does **not** clip them: the actuator limits (u1_min, u1_max,
u2_max), lags and rate limits are the plant's. `out->signals` (the flight log), in this order:

| index | name | unit |
|---|---|---|
{ys}

`out->estimates`: the observer state the step used ({xo}).

## Parameters (`{P}params`, defaults)
Sample period T_s = {impl.sample_period!r} s, delay = {impl.delay!r} s, quantization steps
{meta["defaults"]["quantization"]} of ({", ".join(implementation_model.CHANNELS)}) (0: none).

| index | gain | default | unit |
|---|---|---|---|
{gains_rows}

| index | model parameter | default | unit |
|---|---|---|---|
{pm_rows}

## What the controller assumes
- It is called exactly every T_s (the sample period of its parameters), with t advancing by T_s;
  the observers are discretized for that period ({meta["discretization"]}): another rate needs another
  `params.sample_period` at init.
- The input it computed at sample k acts from t_k + delay to t_(k+1) + delay (the observer is fed
  that input: (1 - delay/T_s) nu_k + (delay/T_s) nu_(k-1)).
- The model parameters are the controller's model of the plant (its cancellations, input gains,
  flat output, hover thrust); gains the design computes from the model (the sliding surfaces' LQR)
  are in the gains: change them together.
- The measurements are rounded to the quantization steps (after their noise), as in the simulation.
- Its rows of the implementation vector: {", ".join(n for n in q_names if n in CONTROLLER_Q)}.
{zoh_note}"""
