"""`pvtol margins`: gain, phase, delay and disk margins of each loop at hover, Bode and Nyquist plots."""

from __future__ import annotations

import json
from pathlib import Path

from ...contract.errors import InputError
from . import options as opt


def register(sub, names) -> None:
    mg = opt.command(
        sub,
        "margins",
        "gain, phase, delay and disk margins of each loop at hover (python-control)",
        "Break each loop of an ADRC variant at hover, one at a time with the others closed, and give its "
        "gain, phase, delay and disk margins and the Nyquist count (python-control); --out DIR writes "
        "Bode and Nyquist plots. The sliding-mode laws have no linearization: no margins. The margins "
        "are the continuous loop's (an implementation with a sample period or lags is refused).",
    )
    opt.add_controller(mg, names)
    opt.add_json(mg)
    mg.add_argument("--out", default=None, metavar="DIR", help="directory for the Bode and Nyquist PNGs")
    opt.add_parameters(mg)
    opt.add_gains(mg)
    opt.add_progress(mg, "none")
    opt.add_implementation(
        mg,
        keys=("sample_period", "discretization", "delay", "actuator_lag"),
        note="The margins are those of the continuous loop: a sample period or lag is refused.",
    )
    mg.set_defaults(func=run)


def run(args) -> int:
    from ...core.gains import gain_vector
    from ...core.generated import default_generated
    from ...core.validation import resolve_model_parameters, resolve_parameters
    from ...studies.analysis import provenance, provenance_line
    from ...studies.margins import margins, not_applicable

    why = not_applicable(args.controller)
    if why:
        raise InputError(why)
    if args.out:
        opt.check_directory("--out", Path(args.out))
    _, implementation = opt.study_options(args, "margins", simulated=False)
    override = opt.gains(args, args.controller)
    res = margins(args.controller, implementation=implementation, gains_override=override, **opt.plant_and_model(args))
    gen = default_generated()
    p = resolve_parameters(gen, args.parameters)
    pm = resolve_model_parameters(gen, args.model_parameters, p)
    prov = provenance(
        gen,
        args.controller,
        p,
        pm,
        gain_vector(gen, args.controller, pm, override),
        opt.gains_file(args, args.controller),
    )
    if args.json:
        print(json.dumps({**res.to_dict(), "provenance": prov}, indent=2))
    else:
        print(f"{res.controller}: loops broken one at a time at hover, the others closed")
        print(provenance_line(prov))
        print(res.table())
    if args.out:
        paths = res.plot(args.out)
        print(
            f"Bode and Nyquist plots: {len(paths)} files written to {args.out}/",
            file=opt.print_to(args),
        )
    return 0
