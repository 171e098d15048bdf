"""pvtol: flatness-based ADRC of a PVTOL aircraft with an inverted pendular load.

The runtime over ``generated/``: the casadi.Functions that ``make derive``
emits from the symbolic stage in ``derive/``. The package is layered
(docs/architecture.md): ``contract`` (shared with the generator), ``core``
(the generated functions, controllers, gains, checks), ``engines`` (virtual
machine, compiled C, SIMD kernels, wind), ``studies`` (simulation, Monte
Carlo, analysis, maps, margins, tuning, sweeps) and ``interface`` (CLI,
figures). This module only names the public API; each name is imported from
its layer on first use, so ``import pvtol`` loads nothing else.

Examples
--------
>>> import pvtol
>>> f = pvtol.load("plant_ode")
>>> f.name_in()
['x', 'u', 'd', 'p']
"""

from __future__ import annotations

import importlib

# The wheel nests derive/ and generated/ as pvtol/derive and pvtol/generated (pyproject.toml); in a checkout
# they are the repository's derive/ (imported as `derive`, as `python -m derive` does) and generated/ (found by
# path, pvtol.core.generated). Nothing else of the repository (bench/, tests/, docs/) is part of the package.

#: public name -> the module that defines it
_API = {
    **dict.fromkeys(["Generated", "GeneratedMismatchError", "default_generated"], "pvtol.core.generated"),
    **dict.fromkeys(
        [
            "controller_names",
            "default_gains",
            "default_parameters",
            "function_names",
            "gain_names",
            "load",
            "parameter_names",
        ],
        "pvtol.core.defaults",
    ),
    "analyze": "pvtol.studies.analysis",
    **dict.fromkeys(["Implementation"], "pvtol.core.implementation"),
    **dict.fromkeys(["Crosswind", "HeightProfile", "Scenario"], "pvtol.core.scenario"),
    "nonlinear_map": "pvtol.studies.nonlinear_map",
    "export": "pvtol.engines.flight_code",
    **dict.fromkeys(["MarginsResult", "margins"], "pvtol.studies.margins"),
    "StabilityMap": "pvtol.studies.map_grid",
    **dict.fromkeys(["stability_boundary", "stability_map"], "pvtol.studies.stability_map"),
    **dict.fromkeys(["MonteCarloResult", "montecarlo"], "pvtol.studies.monte_carlo"),
    **dict.fromkeys(["SimulationResult", "simulate"], "pvtol.studies.simulation"),
    **dict.fromkeys(["SilResult", "sil"], "pvtol.studies.software_in_the_loop"),
    **dict.fromkeys(["statespace", "system_names"], "pvtol.studies.statespace"),
    **dict.fromkeys(["TuneResult", "load_gains", "tune"], "pvtol.studies.tuning"),
    **dict.fromkeys(["read_sweep", "sweep"], "pvtol.studies.sweeps"),
}

__all__ = sorted(_API)


def __getattr__(name: str):
    module = _API.get(name)
    if module is None:
        raise AttributeError(f"module 'pvtol' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # once: later lookups do not come here
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
