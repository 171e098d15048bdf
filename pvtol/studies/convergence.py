"""Step-size convergence of the indices: the same scenario at several RK4 steps dt.

The wind is a zero-order hold at its own period (design.toml ``[wind] period``),
so refining dt changes only the integration error, not the disturbance: the
indices of a loop whose right-hand side is smooth converge as dt^4, those of
the sliding-mode law (sign() evaluated in every RK4 stage) need not converge
at all. ``dt_convergence`` tabulates every index of every controller at each
dt, and ``rankings`` tells which controller ranking of a common index holds at
every dt, the only rankings docs/scenario.md states.
"""

from __future__ import annotations

from .simulation import common_index_names, metric_keys, simulate

#: the steps of the table: the paper's 0.01 s, halved twice
DTS = (0.01, 0.005, 0.0025)


def dt_convergence(
    controllers=None, dts=DTS, wind_seeds=(None, 1), generated=None, *, scenario=None, implementation=None
) -> list:
    """Every index of every controller at every step ``dt``.

    Parameters
    ----------
    controllers : sequence of str, optional
        Default: every controller of the manifest.
    dts : sequence of float
        RK4 steps; each must divide the wind period.
    wind_seeds : sequence of (int or None)
        Scenarios: None is the run without wind.
    generated : pvtol.Generated, optional
        Another generated/ directory.
    scenario : pvtol.Scenario, optional
        The scenario refined (default design.toml's); each row replaces its ``dt``.
    implementation : pvtol.Implementation, optional
        How the controllers run (default the continuous loop); with a sample period every dt must
        divide it.

    Returns
    -------
    list of dict
        One row per (controller, wind, dt): ``controller``, ``wind``, ``dt`` and
        the run's metrics.
    """
    from ..core.generated import default_generated
    from ..core.scenario import Scenario

    gen = generated or default_generated()
    controllers = list(controllers or gen.controller_names())
    base = Scenario() if scenario is None else scenario
    rows = []
    for seed in wind_seeds:
        for c in controllers:
            for dt in dts:
                r = simulate(
                    c,
                    wind_seed=seed,
                    scenario=base.replace(dt=float(dt)),
                    implementation=implementation,
                    generated=gen,
                )
                rows.append(
                    {
                        "controller": c,
                        "wind": "no-wind" if seed is None else f"wind-seed-{seed}",
                        "dt": float(dt),
                        **{k: r.metrics[k] for k in metric_keys(gen, c)},
                    }
                )
    return rows


def rankings(rows, generated=None) -> list:
    """For each scenario and common index: the order of the controllers at each dt, and whether it holds.

    Diverged runs rank last (their integrals stop when they diverge).

    Parameters
    ----------
    rows : list of dict
        ``dt_convergence`` output.
    generated : pvtol.Generated, optional

    Returns
    -------
    list of dict
        ``wind``, ``index``, ``orders`` ({dt: [controllers, best first]}) and
        ``holds`` (the same order at every dt).
    """
    from ..core.generated import default_generated

    gen = generated or default_generated()
    out = []
    winds = list(dict.fromkeys(r["wind"] for r in rows))
    dts = list(dict.fromkeys(r["dt"] for r in rows))
    for wind in winds:
        for index in common_index_names(gen):
            orders = {}
            for dt in dts:
                sel = [r for r in rows if r["wind"] == wind and r["dt"] == dt]
                sel.sort(key=lambda r: (r["diverged"], r[index]))
                orders[dt] = [r["controller"] for r in sel]
            first = next(iter(orders.values()))
            out.append(
                {"wind": wind, "index": index, "orders": orders, "holds": all(o == first for o in orders.values())}
            )
    return out


def format_table(rows, generated=None) -> str:
    """``dt_convergence`` rows as text: every index of every controller and scenario at each dt.

    Parameters
    ----------
    rows : list of dict
    generated : pvtol.Generated, optional
    """
    keys = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    lines = [keys] + [
        ["-" if r.get(k) is None else f"{r[k]:.6g}" if isinstance(r[k], float) else str(r[k]) for k in keys]
        for r in rows
    ]
    widths = [max(len(line[i]) for line in lines) for i in range(len(keys))]
    text = "\n".join("  ".join(c.rjust(w) for c, w in zip(line, widths)) for line in lines)
    text += "\n\nrankings of the common indices (best first; a diverged run ranks last):\n"
    for r in rankings(rows, generated):
        orders = {tuple(o) for o in r["orders"].values()}
        verdict = (
            "holds at every dt"
            if r["holds"]
            else "CHANGES with dt: " + "; ".join(f"dt = {dt:g}: {' < '.join(o)}" for dt, o in r["orders"].items())
        )
        text += (
            f"  {r['wind']:>12}  {r['index']:>13}: "
            + (" < ".join(next(iter(orders))) + ", " if r["holds"] else "")
            + verdict
            + "\n"
        )
    return text
