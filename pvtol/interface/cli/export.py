"""`pvtol export`: the sampled controller as a self-contained C99 library (the flight code)."""

from __future__ import annotations

from ...contract.errors import InputError
from . import options as opt


def register(sub, names) -> None:
    x = opt.command(
        sub,
        "export",
        "the sampled controller as a self-contained C99 library (flight code)",
        "Write the sampled controller as C99 flight code into --out: pvtol_<c>.h and pvtol_<c>.c (no heap, "
        "no global state, <math.h> only; init, step, reset), an interface document pvtol_<c>.md, a "
        "minimal flight loop example_<c>.c and pvtol_<c>.json. In double precision its step computes "
        "what `pvtol simulate` computes at the samples, bit for bit, for a simulation whose RK4 step dt "
        "divides the sample period (docs/implementing.md).",
    )
    opt.add_controller(x, names)
    x.add_argument("--precision", choices=("double", "single"), default="double", help="real type (default double)")
    x.add_argument("--out", required=True, metavar="DIR", help="output directory")
    opt.add_gains(x, "gains file (as `pvtol tune` writes it) for the defaults; default design.toml's")
    opt.add_parameters(x)
    opt.add_progress(x, "none")
    opt.add_implementation(
        x,
        keys=(
            "sample_period",
            "discretization",
            "delay",
            "quantization",
            "observer_input",
            "observer_start",
            "estimator",
            "controller_limits",
            "controller_actuator_lag",
        ),
        period_required=True,
        period_help="the sample period (s) of the defaults: any T_s > 0 (a simulation that "
        "replays the library needs an RK4 step dividing it); overridable at init",
        note="The noise, lags and limits are the plant's, not the controller's: the library holds none of them; "
        "its own model of the actuators is --controller-limit and --controller-lag.",
    )
    x.set_defaults(func=run)


def run(args) -> int:
    from ...core.generated import default_generated
    from ...engines.flight_code import export

    gen = default_generated()
    if args.parameters:
        raise InputError("--parameter: the flight code holds the controller's model only; give --model-parameter")
    _, implementation = opt.study_options(args, "export", simulated=False)
    exp = export(
        args.controller,
        out=args.out,
        implementation=implementation,
        precision=args.precision,
        gains_override=opt.gains(args, args.controller, gen=gen),
        model_parameters=args.model_parameters,
        generated=gen,
    )
    print(f"wrote {', '.join(str(p) for p in exp.files.values())}")
    return 0
