"""How the tests compare a run's metrics across paths: a Monte Carlo array entry against simulate's value.

simulate reports an undefined verdict as None (``settled`` where the horizon ends before the hover window),
a Monte Carlo as NaN; the same bits otherwise.
"""

from __future__ import annotations

import math


def same(run_value, metric) -> bool:
    """Whether a Monte Carlo's ``runs[key][i]`` is simulate's ``metrics[key]``: both undefined, or equal."""
    undefined = metric is None or (isinstance(metric, float) and math.isnan(metric))
    if undefined:
        return math.isnan(float(run_value))
    return float(run_value) == float(metric)
