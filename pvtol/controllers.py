"""Controller names and the generated functions behind them, all from the manifest.

The one list of controllers is the ``controllers`` table of generated/manifest.json
(``Generated.controller_names()``): whatever ``make derive`` writes there, the
API and the CLI accept.
"""


def check(gen, name: str) -> str:
    """``name`` if ``gen`` has such a controller, else a ValueError naming the allowed ones."""
    gen.controller(name)
    return name


def function_name(gen, controller: str) -> str:
    """The generated closed-loop function of ``controller`` (``closed_loop_<tag>``)."""
    return gen.controller(controller)["function"]


def tag(gen, controller: str) -> str:
    """The controller's name as it appears in generated names (``adrc-printed`` -> ``adrc_printed``)."""
    return function_name(gen, controller).removeprefix("closed_loop_")
