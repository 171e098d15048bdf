"""Tables of the command line: rows of metrics as text, with the units of each column (pandas)."""

from __future__ import annotations

from ...core.units import unit

#: a line under every table of run metrics that has below_ground: what it says
BELOW_GROUND_NOTE = (
    "below_ground: y_v < 0 at some time (min_y, m). y_d starts and ends on the ground, y = 0, and the model has no "
    "ground contact: the loops dip a few millimetres below it just after the start (adrc: -3 mm at t = 0.4 s) and at "
    "the landing (smc: -8 mm at t = 25.8 s), so every run of the scenario says True. It flags the model's missing "
    "ground, not a crash (a crash is `diverged`; `settled`: still at hover, docs/scenario.md)."
)


def columns(rows) -> list:
    """Every key of the rows, in first-seen order (a controller's own indices included)."""
    keys: list = []
    for r in rows:
        keys += [k for k in r if k not in keys]
    return keys


def _cell(v) -> str:
    return "-" if v is None else f"{v:.6g}" if isinstance(v, float) else str(v)


def metrics_table(rows, units=True) -> str:
    """Rows of metrics as text: a column per key, its unit under its name where it has one; '-' where a row
    (a controller) does not define the key."""
    import pandas as pd

    head = columns(rows)
    frame = pd.DataFrame([[_cell(r.get(h)) for h in head] for r in rows], columns=head)
    if units:
        frame.columns = pd.MultiIndex.from_arrays([head, [unit(h) or "" for h in head]])
    return frame.to_string(index=False, justify="right")
