"""From an assumptions file to the complete content of generated/.

``run`` derives the model and the control scheme, turns every result into a
FunctionSpec, renders the modules, the manifest and the equations report,
and writes them atomically.
"""

from __future__ import annotations

import importlib.util
import json
import tempfile
from pathlib import Path

import casadi
import sympy as sp

from pvtol.contract import kernel_symbols, rk4
from pvtol.contract import sampled as sampled_loop
from pvtol.contract.assumptions import load_assumptions, load_design, manifest_sha256, sha256_of, source_hash

from . import PINNED
from .control import crosswind as wind
from .control import scheme as control
from .control import sensor_noise
from .control.observer_gains import hurwitz_gains
from .emit import batch_kernels as emit_batch
from .emit import casadi_functions as emit
from .emit import numpy_reference as emit_numpy
from .emit.writer import file_sha256, write_tree
from .mechanics import flat_output as fo
from .mechanics import symbols as s
from .mechanics.model import derive_model
from .paper import report

HERE = Path(__file__).resolve().parent


_wn, _eps = sp.symbols(r"\omega_n \epsilon", positive=True)


def _p_input(md):
    return ("p", md.p, "model parameters (" + ", ".join(str(x) for x in md.p) + "), see pvtol.parameter_names()")


def model_specs(md) -> list[emit.FunctionSpec]:
    """FunctionSpecs of the model results (issue: the symbolic stage)."""
    F = emit.FunctionSpec
    p_in = _p_input(md)
    x_in = ("x", s.state, "plant state (x_v, y_v, alpha, theta, then their rates)")
    lag, tan, flat, full = md.lagrangian, md.tangent, md.flat, md.full
    red_state = [s.x_v, s.dx_v, s.y_v, s.dy_v, s.theta, s.dtheta]
    specs = [
        F(
            "plant_ode",
            """
            The plant of (3): x' = (q', M(q)^-1 (U - C(q, q') q' - G(q)) + D), with the
            accelerations (4)-(8) and disturbance terms (9)-(12) as derived.""",
            "derive/mechanics/lagrangian.py",
            [
                x_in,
                ("u", list(s.u), "inputs (u_1, u_2) of (2)"),
                ("d", list(s.d), "wind amplitudes (d_x, d_y, d_alpha) of (2)"),
                p_in,
            ],
            [("xdot", md.xdot, "time derivative of x")],
        ),
        F(
            "mass_matrix",
            "Inertia matrix M(q), Coriolis matrix C(q, q') and gravity G(q) of (3).",
            "derive/mechanics/lagrangian.py",
            [x_in, p_in],
            [
                ("M", lag.M, "inertia matrix"),
                ("C", lag.C, "Coriolis matrix (Christoffel form)"),
                ("G", lag.G, "gravity vector"),
            ],
        ),
        F(
            "plant_energy",
            "Total energy K_v + K_p + P_v + P_p of Section 2 (conserved for u = 0, d = 0).",
            "derive/mechanics/lagrangian.py",
            [x_in, p_in],
            [("E", sp.Matrix([lag.energy]), "total energy (J)")],
        ),
        F(
            "lagrangian",
            "The Lagrangian L = K_v + K_p - P_v - P_p of (1).",
            "derive/mechanics/lagrangian.py",
            [x_in, p_in],
            [("L", sp.Matrix([lag.L]), "Lagrangian (J)")],
        ),
        F(
            "disturbance_terms",
            "The disturbance terms (D_x, D_y, D_alpha, D_theta) = M^-1 d of (9)-(12).",
            "derive/mechanics/lagrangian.py",
            [x_in, ("d", list(s.d), "wind amplitudes (d_x, d_y, d_alpha)"), p_in],
            [("D", lag.D, "disturbance accelerations")],
        ),
        F(
            "reduced_disturbance_terms",
            "The disturbance terms (D_x, D_y, D_theta) of the reduced model, (22)-(24).",
            "derive/mechanics/reduced_model.py",
            [
                ("x", red_state, "reduced state (x_1, x_2, y_1, y_2, theta_1, theta_2)"),
                ("r", list(s.r), "auxiliary inputs (r_1, r_2)"),
                ("d", list(s.d), "wind amplitudes"),
                p_in,
            ],
            [("D", md.reduced.D, "disturbance accelerations")],
        ),
        F(
            "observer_gains",
            """
            Observer gains of (48)-(51): the coefficients lambda_1 .. lambda_2k of
            (s^2 + 2 epsilon omega_n s + omega_n^2)^k for k = 1, 2, 3.""",
            "derive/control/observer_gains.py",
            [("omega_n", [_wn], "natural frequency"), ("epsilon", [_eps], "damping")],
            [(f"lambda_{k}", sp.Matrix(hurwitz_gains(_wn, _eps, k)), f"k = {k}") for k in (1, 2, 3)],
        ),
        F(
            "reduced_model",
            """
            The reduced model (19)-(21) with disturbance terms (22)-(24): the plant
            with u_1 = sqrt(r_1^2 + r_2^2), alpha = atan2(r_2, r_1) of (18).""",
            "derive/mechanics/reduced_model.py",
            [
                ("x", red_state, "reduced state (x_1, x_2, y_1, y_2, theta_1, theta_2) of (25)"),
                ("r", list(s.r), "auxiliary inputs (r_1, r_2) of (18)"),
                ("d", list(s.d), "wind amplitudes (d_x, d_y, d_alpha)"),
                p_in,
            ],
            [("xdot", md.reduced.f, "time derivative of x")],
        ),
        F(
            "tangent_linearization",
            """
            Tangent linearization (25) of the reduced model at hover
            (r_1 = g (m_v + m_p), r_2 = 0): states (x_1, x_2, y_1, y_2, theta_1, theta_2),
            inputs (r_1delta, r_2delta).""",
            "derive/mechanics/tangent_linearization.py",
            [p_in],
            [("A", tan.A, "state matrix"), ("B", tan.B, "input matrix")],
        ),
        F(
            "height_subsystem",
            "Height subsystem (26): states (y_1, y_2), input r_1delta.",
            "derive/mechanics/tangent_linearization.py",
            [p_in],
            [("A_h", tan.A_h, "state matrix"), ("B_h", tan.B_h, "input matrix")],
        ),
        F(
            "horizontal_pendulum_subsystem",
            """
            Horizontal-pendulum subsystem (27) = (32)-(33): states
            X_hp = (x_1, x_2, theta_1, theta_2), input r_2delta.""",
            "derive/mechanics/tangent_linearization.py",
            [p_in],
            [("A_hp", tan.A_hp, "state matrix"), ("B_hp", tan.B_hp, "input matrix")],
        ),
        F(
            "controllability",
            "Kalman controllability matrix C_k = [B, AB, A^2 B, A^3 B] of (33) and its determinant.",
            "derive/mechanics/flat_output.py",
            [p_in],
            [("C_k", flat.C_k, "controllability matrix"), ("det_C_k", sp.Matrix([flat.det_C_k]), "determinant")],
        ),
        F(
            "flat_output",
            """
            The flat output F = c_f X_hp of (34), c_f = Gamma [0 0 0 1] C_k^-1; the
            map (35) T = [c_f; c_f A; c_f A^2; c_f A^3] with (F, F', F'', F''') = T X_hp,
            its inverse T_inv of (37), and the input-output model (38)
            F^(4) = a (F, F', F'', F''') + b_f r_2delta.""",
            "derive/mechanics/flat_output.py",
            [p_in],
            [
                ("c_f", flat.c_f, "flat output row (34)"),
                ("Gamma", sp.Matrix([flat.Gamma]), "normalisation of (34)"),
                ("T", flat.T, "(35)"),
                ("T_inv", flat.T_inv, "(37)"),
                ("a", flat.a, "coefficients of (38)"),
                ("b_f", sp.Matrix([flat.b_f]), "input gain c_f A^3 B of (38)-(39)"),
            ],
        ),
        F(
            "flat_parametrization",
            """
            Differential parametrization (37): X_hp and r_2delta from the flat output
            and its derivatives (F, F', F'', F''', F^(4)).""",
            "derive/mechanics/flat_output.py",
            [("F", list(fo.F_SYMS), "flat output and derivatives (F, F', F'', F''', F^(4))"), p_in],
            [
                ("X_hp", flat.X_of_F, "(x_1, x_2, theta_1, theta_2)"),
                ("r_2delta", sp.Matrix([flat.r2_of_F]), "incremental input"),
            ],
        ),
        F(
            "full_linearization",
            """
            Full tangent linearization (A1) of the original model at hover in
            (u_1delta, u_2), state order (y, y', alpha, alpha', x, x', theta, theta').""",
            "derive/mechanics/full_linearization.py",
            [p_in],
            [("A_L", full.A_L, "state matrix"), ("B_L", full.B_L, "input matrix")],
        ),
        F(
            "full_linearization_split",
            "The decoupled parts (A2) in (y, y') and (A3) in (alpha, alpha', x, x', theta, theta').",
            "derive/mechanics/full_linearization.py",
            [p_in],
            [
                ("A_Lh", full.A_Lh, "(A2) state matrix"),
                ("B_Lh", full.B_Lh, "(A2) input matrix"),
                ("A_Ltheta", full.A_Ltheta, "(A3) state matrix"),
                ("B_Ltheta", full.B_Ltheta, "(A3) input matrix"),
            ],
        ),
    ]
    names = {sym: s.CODE_NAMES[sym] for sym in s.CODE_NAMES}
    names.update({_wn: "omega_n", _eps: "epsilon"})
    for f, c in zip(fo.F_SYMS, fo.F_CODE):
        names[f] = c
    for spec in specs:
        spec.code_names = names
    return specs


def check_versions():
    have = {"sympy": sp.__version__, "casadi": casadi.__version__}
    bad = {k: v for k, v in have.items() if v != PINNED[k]}
    if bad:
        raise SystemExit(
            "derive: generated/ is written with pinned versions "
            + ", ".join(f"{k}=={PINNED[k]}" for k in PINNED)
            + "; installed: "
            + ", ".join(f"{k} {v}" for k, v in have.items())
            + ". Run `make install` (or pip install -e .) first."
        )


def render(assumptions_path, design_path) -> dict[str, bytes]:
    """Derive everything and return generated/'s files as {path: bytes}."""
    check_versions()
    assumptions = load_assumptions(assumptions_path)
    design = load_design(design_path)
    md = derive_model(assumptions)
    cd = control.derive_control(md, design)
    specs = model_specs(md) + control.control_specs(md, cd) + [wind.spec()]

    a_hash = assumptions.hash
    header_tmpl = (
        "# Generated by `make derive` (python -m derive) from {source}. DO NOT EDIT.\n"
        f"# sympy {sp.__version__}, casadi {casadi.__version__}; "
        f"assumptions sha256 {a_hash}\n"
    )
    files: dict[str, bytes] = {}
    functions = {}
    for spec in specs:
        text = emit.render_function(spec, header_tmpl.format(source=spec.source))
        fname = f"{spec.name}.py"
        files[fname] = text.encode()
        functions[spec.name] = {
            "module": fname,
            "source": spec.source,
            "inputs": [[n, len(v)] for n, v, _ in spec.inputs],
            "outputs": [[n, list(sp.Matrix(o).shape)] for n, o, _ in spec.outputs],
        }
    files["reference_numpy.py"] = emit_numpy.render_module(
        {
            f"closed_loop_{control.code_name(n)}": (loop, md.p, control.code_names(loop))
            for n, loop in control.emitted_loops(cd).items()
        },
        header_tmpl.format(source="derive/emit/numpy_reference.py"),
    ).encode()
    zig = sensor_noise.tables()
    files["ziggurat.py"] = sensor_noise.render_module(
        zig, header_tmpl.format(source="derive/control/sensor_noise.py")
    ).encode()
    files[emit_batch.ZIGGURAT_HEADER] = (
        _c_header(header_tmpl, f"derive/emit/templates/{emit_batch.ZIGGURAT_TEMPLATE}")
        + emit_batch.render_ziggurat(sensor_noise.render_c_tables(zig))
    ).encode()
    compiled = emit_c(files, cd, design, header_tmpl)
    files["EQUATIONS.md"] = report.render(
        assumptions, md, cd, header_tmpl.format(source="derive/paper/report.py")
    ).encode()
    manifest = {
        "generator": "python -m derive",
        "versions": {"sympy": sp.__version__, "casadi": casadi.__version__},
        "assumptions_sha256": a_hash,
        "assumptions": assumptions.normalised(),
        "design_sha256": sha256_of(design),
        "design": design,
        "derive_source_sha256": source_hash(),
        "parameters": {"names": assumptions.parameter_names, "defaults": list(assumptions.parameters.values())},
        "rotors": dict(assumptions.rotors),
        "controllers": control.manifest_entry(cd),
        "compiled": compiled,
        "functions": functions,
        "files": {k: file_sha256(v) for k, v in sorted(files.items())},
    }
    manifest["manifest_sha256"] = manifest_sha256(manifest)  # the runtime refuses an edited manifest
    files["manifest.json"] = (json.dumps(manifest, indent=2, sort_keys=True) + "\n").encode()
    return files


def _import_file(path: Path):
    spec = importlib.util.spec_from_file_location(f"_derive_emitted_{path.stem}", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _c_header(header_tmpl: str, source: str) -> str:
    """The generated-file header as C comments."""
    head = header_tmpl.format(source=source).replace("# ", "/* ", 1).rstrip("\n")
    return head.replace("\n# ", " */\n/* ") + " */\n"


def emit_c(files: dict, cd, design: dict, header_tmpl: str) -> dict:
    """Add the C source of the RK4 functions of every closed loop to ``files``.

    The closed loops are built from the modules just rendered (written to a
    scratch directory and imported like the runtime does), composed into RK4
    steps, chunked trajectories and index folds (pvtol/contract/rk4.py), and written
    by CasADi's code generator. Returns the manifest entry.
    """
    sim = design["simulation"]
    entry = {"chunk": rk4.CHUNK, "monitor": list(rk4.MONITOR), "controllers": {}}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        (tmp / "wind_from_uniform.py").write_bytes(files["wind_from_uniform.py"])
        wind_map = _import_file(tmp / "wind_from_uniform.py").build()
        for name, (template, text) in emit_batch.HEADERS.items():
            files[name] = (_c_header(header_tmpl, f"derive/emit/templates/{template}") + text).encode()
        files["wind.c"] = emit_batch.render_wind(
            wind_map, _c_header(header_tmpl, "derive/emit/batch_kernels.py")
        ).encode()
        entry["wind"] = {"source": "wind.c", "function": "pvtol_wind_map", "generated": wind_map.name()}
        for name in control.emitted_loops(cd):
            tag = control.code_name(name)
            states = cd.loops[name].state_code
            entry["controllers"][name] = _emit_loop_c(files, tmp, tag, states, sim, wind_map, header_tmpl)
            # the loop designed on the plant (closed_loop_<tag>_matched), run when p_model equals p
            entry["controllers"][name]["matched"] = _emit_loop_c(
                files, tmp, f"{tag}_matched", states, sim, wind_map, header_tmpl, f"closed_loop_{tag}_matched"
            )
            entry["controllers"][name]["sampled"] = _emit_sampled_c(files, tmp, cd, name, sim, header_tmpl, wind_map)
    for name, source in cd.law_of.items():  # the same law: the same compiled code
        entry["controllers"][name] = entry["controllers"][source]
    return entry


def _emit_loop_c(
    files: dict, tmp: Path, tag: str, state_names, sim: dict, wind_map, header_tmpl: str, module: str | None = None
) -> dict:
    """rk4_<tag>.c and batch_<tag>.c of the closed loop ``module`` (default closed_loop_<tag>); its manifest entry."""
    module = f"{module or f'closed_loop_{tag}'}.py"
    (tmp / module).write_bytes(files[module])
    closed = _import_file(tmp / module).build()
    fns = rk4.functions(closed, tag, state_names, sim["position_bound"], sim["rate_bound"])
    cname = f"rk4_{tag}.c"
    cg = casadi.CodeGenerator(cname, {"with_header": False, "verbose": False})
    for fn in fns.values():
        cg.add(fn)
    cg.generate(str(tmp) + "/")
    text = (tmp / cname).read_text()
    files[cname] = (_c_header(header_tmpl, "pvtol/contract/rk4.py") + text).encode()
    bname = f"batch_{tag}.c"
    bhead = _c_header(header_tmpl, "derive/emit/batch_kernels.py")
    files[bname] = emit_batch.render(tag, fns["monitored_step"], wind_map, bhead).encode()
    return {
        "batch": {
            "source": bname,
            "kernel": f"pvtol_batch_{tag}",
            "math": f"pvtol_math_{tag}",
            "lanes_kernel": f"pvtol_batch_lanes_{tag}",
            "lanes": emit_batch.LANES,
            "tag": tag,
            "sizes": {n: int(fns["monitored_step"].size1_in(n)) for n in ("acc", "d", "p", "p_model", "k")},
        },
        "source": cname,
        "functions": {role: fn.name() for role, fn in fns.items()},
        "state_size": int(fns["step"].size1_in("xa")),
    }


def _emit_sampled_c(files: dict, tmp: Path, cd, name: str, sim: dict, header_tmpl: str, wind_map) -> dict:
    """rk4_<tag>_sampled.c and batch_<tag>_sampled.c: the sampled-data loop of ``name`` (pvtol/contract/sampled.py)
    and its Monte Carlo kernel (wind and noise drawn in C); their manifest entry."""
    tag = control.code_name(name)
    built = {}
    entry = control.sampled_entry(cd, name)
    applied = entry["applied_function"]
    for module in ("plant_ode", f"sampled_law_{tag}", f"sampled_integrands_{tag}") + ((applied,) if applied else ()):
        (tmp / f"{module}.py").write_bytes(files[f"{module}.py"])
        built[module] = _import_file(tmp / f"{module}.py").build()
    loop = cd.loops[name]
    parts = sampled_loop.Parts(
        built["plant_ode"],
        built[f"sampled_law_{tag}"],
        built[f"sampled_integrands_{tag}"],
        entry,
        len(loop.state) - len(entry["observer_names"]),
        len(loop.k),
        built.get(applied),
    )
    names = sampled_loop.state_names(loop.state_code[: parts.n_plant], entry)
    fns = sampled_loop.functions(parts, tag, names, sim["position_bound"], sim["rate_bound"])
    cname = f"rk4_{tag}_sampled.c"
    cg = casadi.CodeGenerator(cname, {"with_header": False, "verbose": False})
    for fn in fns.values():
        cg.add(fn)
    cg.generate(str(tmp) + "/")
    files[cname] = (_c_header(header_tmpl, "pvtol/contract/sampled.py") + (tmp / cname).read_text()).encode()
    bname = f"batch_{tag}_sampled.c"
    mon = fns["monitored_step"]
    files[bname] = emit_batch.render_sampled(
        tag,
        mon,
        wind_map,
        len(sampled_loop.CHANNELS),
        _c_header(header_tmpl, "derive/emit/batch_kernels.py"),
        sampled_loop.D_ROWS,
    ).encode()
    batch = {
        "source": bname,
        "kernel": kernel_symbols.SAMPLED_KERNEL.format(tag=tag),
        "math": kernel_symbols.SAMPLED_MATH.format(tag=tag),
        "lanes": emit_batch.LANES,
        "tag": tag,
        "stream_max": emit_batch.STREAM_MAX,
        "sizes": {n: int(mon.size1_in(n)) for n in ("acc", "d", "p", "p_model", "k")}
        | {"wind": int(wind_map.size1_out(0)), "noise": len(sampled_loop.CHANNELS)},
    }
    return {
        "source": cname,
        "functions": {role: fn.name() for role, fn in fns.items()},
        "state_size": int(fns["step"].size1_in("xa")),
        "batch": batch,
    }


def run(assumptions_path, design_path, out_dir) -> dict[str, bytes]:
    files = render(assumptions_path, design_path)
    write_tree(Path(out_dir), files)
    return files
