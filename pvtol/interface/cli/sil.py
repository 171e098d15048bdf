"""`pvtol sil DIR`: replay `pvtol simulate` against the flight library exported to DIR (software in the loop)."""

from __future__ import annotations

from . import options as opt


def register(sub, names) -> None:
    x = opt.command(
        sub,
        "sil",
        "replay the simulation against an exported flight library (software in the loop)",
        "Build the library that `pvtol export` wrote to DIR with the documented flags, fly it at the samples "
        "against the simulation's plant, and print the largest difference from `pvtol simulate` per output "
        "(plant states, observer states, the input the plant receives, the held signals). The controller's "
        "side (sample period, delay, quantization, discretization, estimator, observer input and start, its "
        "actuator model) is the library's; the plant's noise, lags and limits are the flags. Exit status 1 when "
        "a double-precision library differs from the simulation's bits, 0 otherwise (a single-precision "
        "library's differences are its rounding: read them).",
    )
    x.add_argument("directory", metavar="DIR", help="the --out of one pvtol export")
    x.add_argument("--wind-seed", dest="wind_seed", type=int, default=3, metavar="N", help="crosswind seed (default 3)")
    opt.add_scenario(x)
    opt.add_implementation(
        x,
        keys=("noise", "actuator_lag", "limits"),
        note="The plant's side of the run only: the controller's is the library's.",
    )
    x.set_defaults(func=run)


def run(args) -> int:
    from ...core.implementation import Implementation
    from ...core.scenario import Scenario
    from ...studies.software_in_the_loop import sil

    given = opt.shorthand(args)
    scenario = Scenario().replace(**{k: given[k] for k in ("dt", "horizon", "theta0") if k in given})
    # the plant's side only (its sample period is the library's, replaced by sil)
    plant = Implementation(sample_period=1.0).replace(
        **{k: given[k] for k in ("noise", "actuator_lag", "limits") if k in given}
    )
    r = sil(args.directory, implementation=plant, scenario=scenario, wind_seed=args.wind_seed)
    width = max(len(n) for n in r.differences)
    print(f"software in the loop: {r.controller}, {r.precision} precision, {r.steps} RK4 steps")
    print(f"{'output'.ljust(width)}  largest |library - simulate|")
    for name, v in r.differences.items():
        print(f"{name.ljust(width)}  {v:.3g}")
    if r.bit_for_bit:
        print("verdict: bit for bit (every difference 0)")
        return 0
    worst = max(r.differences, key=r.differences.get)
    print(f"verdict: differs (largest at {worst}: {r.differences[worst]:.3g})")
    return 0 if r.precision == "single" else 1
