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
import os

# The repository has derive/ and generated/ beside pvtol/; the wheel nests
# them as pvtol/derive and pvtol/generated (pyproject.toml). In a checkout
# (editable install or PYTHONPATH) the repository root is searched too, so
# that `pvtol.derive` is this checkout's derive/, whatever else is installed.
_ROOT = os.path.dirname(os.path.abspath(__path__[0]))
if not os.path.isdir(os.path.join(__path__[0], "derive")) and os.path.isfile(os.path.join(_ROOT, "pyproject.toml")):
    __path__.append(_ROOT)

#: public name -> the module that defines it
_API = {
    **dict.fromkeys(["Generated", "GeneratedMismatchError", "default_generated"], "pvtol.core.generated"),
    **dict.fromkeys(["controller_names", "default_gains", "default_parameters", "function_names", "gain_names", "load",
                     "parameter_names"], "pvtol.core.defaults"),
    "analyze": "pvtol.studies.analysis",
    "export": "pvtol.engines.flight_code",
    **dict.fromkeys(["MarginsResult", "margins"], "pvtol.studies.margins"),
    **dict.fromkeys(["StabilityMap", "stability_boundary", "stability_map"], "pvtol.studies.stability_map"),
    **dict.fromkeys(["MonteCarloResult", "montecarlo"], "pvtol.studies.monte_carlo"),
    **dict.fromkeys(["SimulationResult", "simulate"], "pvtol.studies.simulation"),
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
