"""`pvtol analyze`: the closed loop's eigenvalues at hover, of the continuous or of the sampled-data loop."""

from __future__ import annotations

import json

from ...contract.errors import InputError
from . import options as opt


def register(sub, names) -> None:
    a = opt.command(
        sub,
        "analyze",
        "closed-loop eigenvalues at hover (continuous or sampled loop)",
        "The eigenvalues of the closed loop linearized at its hover equilibrium (for the sliding-mode laws: "
        "of the equivalent-control dynamics on the sliding surfaces), with the manifest's hashes, the "
        "parameter values and the gains they ran on. With --sample-period (or --actuator-lag) the loop "
        "of the implementation model: the sampled-data loop's eigenvalues at its samples, its spectral "
        "radius and equivalent abscissa.",
    )
    opt.add_controller(a, names)
    opt.add_json(a)
    a.add_argument("--margins", action="store_true", help="the loop margins instead (as `pvtol margins`)")
    a.add_argument("--out", default=None, metavar="DIR", help="with --margins: directory for the Bode and Nyquist PNGs")
    opt.add_parameters(a)
    opt.add_gains(a)
    opt.add_progress(a, "none")
    opt.add_scenario(a, keys=("dt",))
    opt.add_implementation(
        a,
        keys=("sample_period", "discretization", "delay", "actuator_lag"),
        period_help="the sampled-data loop's period (s): its eigenvalues at the samples",
    )
    a.set_defaults(func=run)


def run(args) -> int:
    from ...core.generated import default_generated
    from ...studies.analysis import analyze, provenance_line
    from . import margins

    if args.margins:
        return margins.run(args)
    if args.out:
        raise InputError("--out DIR is for the margins' plots: `pvtol margins --out DIR` (or analyze --margins)")
    path = opt.gains_file(args, args.controller)
    scenario, implementation = opt.study_options(args, "analyze", simulated=False)
    res = analyze(
        args.controller,
        scenario=scenario,
        implementation=implementation,
        gains_override=opt.gains(args, args.controller),
        **opt.plant_and_model(args),
    )
    res["provenance"]["gains_file"] = path
    if args.json:
        print(json.dumps(res, indent=2))
        return 0
    print(f"{res['controller']}: {res['method']}")
    print(provenance_line(res["provenance"]))
    if res["reason"]:
        print(f"no eigenvalues: {res['reason']}")
        return 1
    if res["equilibrium"] is not None and any(res["equilibrium"]):
        names = default_generated().controller(args.controller)["state_names"]
        nz = ", ".join(f"{n} = {v:.6g}" for n, v in zip(names, res["equilibrium"]) if abs(v) > 1e-9)
        print(f"hover equilibrium (residual {res['residual']:.2g}; entries below 1e-9 not shown): {nz or 'zero'}")
    for re, im in res["eigenvalues"]:
        print(f"  {re: .6f} {im:+.6f}j")
    if "spectral_radius" in res:
        print(
            f"spectral radius: {res['spectral_radius']:.6f}, equivalent abscissa log(rho)/T_s "
            f"{res['equivalent_abscissa']:.6f} 1/s ({'stable' if res['stable'] else 'UNSTABLE'})"
        )
    else:
        print(f"largest real part: {res['max_real']:.6f} 1/s ({'stable' if res['stable'] else 'UNSTABLE'})")
    if "rk4" in res:
        r = res["rk4"]
        print(
            f"RK4 at dt = {r['dt']:g} s: {'stable' if r['stable'] else 'UNSTABLE'} for every stable mode "
            f"(largest stable dt {r['largest_stable_dt']:.4g} s); max |lambda| dt = {r['max_abs_lambda_dt']:.3g} "
            f"({'accurate' if r['accurate'] else 'inaccurate'}: rk4_bound {r['bound']:g})"
        )
    return 0
