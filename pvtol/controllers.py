"""Controller names of the API and the CLI, and the generated functions behind them."""

CONTROLLERS = ("adrc", "adrc-printed", "smc", "smc-printed")


def check(name: str) -> str:
    if name not in CONTROLLERS:
        raise ValueError(f"unknown controller {name!r}; allowed: {', '.join(CONTROLLERS)}")
    return name


def tag(controller: str) -> str:
    """The controller's name as it appears in generated names (``adrc-printed`` -> ``adrc_printed``)."""
    return check(controller).replace("-", "_")


def function_name(controller: str) -> str:
    """The generated closed-loop function of ``controller``."""
    return f"closed_loop_{tag(controller)}"
