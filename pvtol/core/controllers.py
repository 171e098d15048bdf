"""Controller names and the generated functions behind them, all from the manifest.

The one list of controllers is the ``controllers`` table of generated/manifest.json
(``Generated.controller_names()``): whatever ``make derive`` writes there, the
API and the CLI accept.

Every controller has two generated closed loops with the same inputs: the split
one (``closed_loop_<tag>``: the plant at p, the controller at p_model) and the
one designed on the plant (``closed_loop_<tag>_matched``: derived with one set of
parameter symbols, p_model not read). The runtime runs the second whenever
p_model equals p (``designed_on_plant``), so that the matched results are those
of the single-parameter derivation bit for bit (derive/control/closed_loop.py).
"""

import numpy as np


def check(gen, name: str) -> str:
    """``name`` if ``gen`` has such a controller, else a ValueError naming the allowed ones."""
    gen.controller(name)
    return name


def designed_on_plant(p, p_model) -> bool:
    """Whether the controller's model equals the plant, value for value (then the matched loop runs)."""
    if (
        type(p) is np.ndarray
        and type(p_model) is np.ndarray
        and p.ndim == p_model.ndim == 1
        and p.dtype == p_model.dtype == np.float64
    ):  # the common case, in Python floats (it runs per call)
        return p.tolist() == p_model.tolist()
    a, b = np.asarray(p, dtype=float), np.asarray(p_model, dtype=float)
    return a.shape == b.shape and bool((a == b).all())  # numpy.array_equal, without its overhead


def function_name(gen, controller: str, matched: bool = False) -> str:
    """The generated closed-loop function of ``controller``: ``closed_loop_<tag>`` (or ``..._matched``)."""
    return gen.controller(controller)["matched_function" if matched else "function"]


def tag(gen, controller: str, matched: bool = False) -> str:
    """The controller's name as it appears in generated names (``adrc-printed`` -> ``adrc_printed``)."""
    return function_name(gen, controller, matched).removeprefix("closed_loop_")


#: the third kind of loop besides split (False) and designed on the plant (True): the sampled-data loop
#: (pvtol/contract/sampled.py), whose implementation's numbers follow the gains in k
SAMPLED = "sampled"


def compiled_entry(gen, controller: str, matched=False) -> dict:
    """The manifest's entry of the C of ``controller``'s closed loop (split, designed on the plant, or SAMPLED)."""
    entry = gen.manifest["compiled"]["controllers"][check(gen, controller)]
    if matched == SAMPLED:
        return entry[SAMPLED]
    return entry["matched"] if matched else entry
