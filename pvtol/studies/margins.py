"""Loop-at-a-time and multi-loop stability margins of the ADRC scheme at hover.

Each loop of Section 3 is broken at the signal through which it closes
(derive/control/loop_breaks.py) with every other loop closed: the alpha loop at u_2,
the height loop at u_1 (and, equivalently at hover, at r_1delta), the
horizontal-pendulum (flat) loop at r_2delta. The loop transfer function L is
read off the linearized closed loop (``statespace('closed_loop_<c>')``): with
the injection w at the point and the controller's command c there, c = -T w
with the loop closed, so opening it gives L = -T / (1 + T) (python-control's
``feedback``). The margins are python-control's: ``stability_margins``
(classical gain, phase; the delay margin from its phase margins and
crossover frequencies) and ``disk_margins`` (balanced, skew 0), the latter
also for the 2x2 loop at the plant input (u_1, u_2).

The sliding-mode law (A4)-(A5) is discontinuous (sign functions of the
surfaces): it has no linearization, so margins of a linearization do not
apply to it; ``margins`` raises a ValueError saying so.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # python-control is imported where it is used (its import takes 1.6 s)
    import control
from ..contract.errors import InputError
from ..core import implementation as implementation_model

# python-control is imported in the functions that use it: its import (scipy.signal, matplotlib) takes about
# 1.6 s, which `import pvtol` (every CLI command, every sweep worker) would pay for simulate or montecarlo too
from .statespace import BREAK_POINTS, statespace

#: (loop, break point) pairs, see the module docstring
LOOPS = (("alpha", "u_2"), ("height", "u_1"), ("height", "r_1delta"), ("flat", "r_2delta"))
#: frequency grid (rad/s) of the frequency-response margins, the disk margins and the plots; below it
#: the multiple pole of L at the origin dominates (and floating point splits it, see ORIGIN_RADIUS)
OMEGA = np.logspace(-2, 3, 2000)
#: eigenvalues of L closer to 0 than this are the multiple pole at the origin (integrators of the plant
#: and the extended states of the observers), which floating point splits into a small cluster
ORIGIN_RADIUS = 1e-2


def not_applicable(controller: str) -> str:
    """Why margins of a linearization do not apply to ``controller`` (None if they do)."""
    if controller.startswith("smc"):
        return (
            f"{controller}: margins of the linearization do not apply: the sliding-mode law (A4)-(A5) is "
            "discontinuous (sign functions of the sliding surfaces) and has no linearization at hover"
        )
    return None


@dataclass
class LoopMargins:
    """Margins of one loop broken at one point, the others closed.

    Attributes
    ----------
    loop, point : str
        The loop ('alpha', 'height', 'flat') and where it is broken.
    L : control.StateSpace
        The loop transfer function (negative feedback: the loop is 1 / (1 + L)).
    gain_margin_upper, gain_margin_lower : float
        The factors k > 1 and k < 1 of L at which the loop first loses stability
        (inf, 0 if none), from the phase crossovers of ``stability_margins``.
    phase_margin : float
        Degrees, at the gain crossover where |phase margin| is least.
    gain_crossover : float
        rad/s, of that phase margin.
    delay_margin : float
        The least delay (s) that destabilizes the loop: min over gain crossovers of PM (rad, in [0, 2 pi)) / w.
    stability_margin : float
        min |1 + L(jw)| on ``OMEGA``.
    disk_margin, disk_gain_margin_db, disk_phase_margin_deg : float
        ``control.disk_margins`` (skew 0): alpha, and the gain (dB, symmetric) and phase (deg) it guarantees.
    open_loop_unstable : int
        Poles of L with real part > sigma (the shift of the Nyquist contour, see ``nyquist_shift``).
    encirclements : int
        Clockwise encirclements of -1 by L(sigma + jw) (``control.nyquist_response``).
    crossings : dict
        All phase crossovers (``w_pc``, ``gain_margins``) and gain crossovers (``w_gc``, ``phase_margins``).
    """

    loop: str
    point: str
    L: control.StateSpace
    gain_margin_upper: float
    gain_margin_lower: float
    phase_margin: float
    gain_crossover: float
    delay_margin: float
    stability_margin: float
    disk_margin: float
    disk_gain_margin_db: float
    disk_phase_margin_deg: float
    open_loop_unstable: int
    encirclements: int
    nyquist_shift: float
    crossings: dict = field(default_factory=dict)

    @property
    def closed_loop_unstable(self) -> int:
        """Closed-loop poles right of the shifted contour by the Nyquist criterion, Z = N + P."""
        return self.encirclements + self.open_loop_unstable


@dataclass
class MarginsResult:
    """Margins of every loop of an ADRC variant at hover.

    Attributes
    ----------
    controller : str
    closed_loop_max_real : float
        Largest real part of the closed-loop eigenvalues (all loops closed).
    loops : list of LoopMargins
    multiloop : dict
        ``control.disk_margins`` of the 2x2 loop at the plant input (u_1, u_2), broken in both channels at
        once: keys ``disk_margin``, ``disk_gain_margin_db``, ``disk_phase_margin_deg``, ``L`` and ``what``.
    """

    controller: str
    closed_loop_max_real: float
    loops: list
    multiloop: dict

    @property
    def stable(self) -> bool:
        """Whether the nominal closed loop is stable (only then are the numbers margins)."""
        return self.closed_loop_max_real < 0

    #: the columns of ``to_dataframe`` with their units
    COLUMNS = {
        "loop": None,
        "point": None,
        "gain_margin_upper": "–",
        "gain_margin_lower": "–",
        "phase_margin": "deg",
        "gain_crossover": "rad/s",
        "delay_margin": "s",
        "stability_margin": "–",
        "disk_margin": "–",
        "disk_gain_margin_db": "dB",
        "disk_phase_margin_deg": "deg",
        "open_loop_unstable": "–",
        "encirclements": "–",
        "closed_loop_unstable": "–",
    }

    def __repr__(self) -> str:
        worst = min((r.disk_margin for r in self.loops), default=float("nan"))
        return (
            f"MarginsResult({self.controller}, {'stable' if self.stable else 'UNSTABLE'} at hover "
            f"(max Re {self.closed_loop_max_real:.4g}), {len(self.loops)} loops, least disk margin {worst:.3g}, "
            f"multi-loop {self.multiloop['disk_margin']:.3g})"
        )

    def to_dataframe(self):
        """The loops as a pandas DataFrame, a row per loop broken at a point (``COLUMNS``); the units in
        ``DataFrame.attrs["units"]`` ({column: unit}), the multi-loop disk margin in ``attrs["multiloop"]``."""
        import pandas as pd

        rows = [{c: getattr(r, c) for c in self.COLUMNS} for r in self.loops]
        df = pd.DataFrame(rows, columns=list(self.COLUMNS))
        df.attrs["units"] = {c: u for c, u in self.COLUMNS.items() if u}
        df.attrs["multiloop"] = {k: v for k, v in self.multiloop.items() if k != "L"}
        df.attrs["controller"] = self.controller
        return df

    def note(self) -> str:
        """What the numbers mean for this closed loop."""
        if self.stable:
            return (
                "closed loop stable at hover: the numbers are margins (how far L may be scaled, rotated, "
                "delayed or disk-perturbed before the loop loses stability)"
            )
        return (
            f"closed loop UNSTABLE at hover (largest real part {self.closed_loop_max_real:.4g}): no margin "
            "exists (it is 0, no perturbation is needed); the crossings of L below are listed for "
            "information only, and the disk margins are set to 0"
        )

    def table(self) -> str:
        """A plain-text table of the loops."""
        head = [
            "loop",
            "break",
            "GM up",
            "GM low",
            "PM deg",
            "w_gc",
            "DM s",
            "|1+L| min",
            "disk a",
            "disk GM dB",
            "disk PM deg",
            "P",
            "N",
            "Z",
        ]
        rows = [head]
        for r in self.loops:
            rows.append(
                [
                    r.loop,
                    r.point,
                    fmt(r.gain_margin_upper),
                    fmt(r.gain_margin_lower),
                    fmt(r.phase_margin),
                    fmt(r.gain_crossover),
                    fmt(r.delay_margin),
                    fmt(r.stability_margin),
                    fmt(r.disk_margin),
                    fmt(r.disk_gain_margin_db),
                    fmt(r.disk_phase_margin_deg),
                    str(r.open_loop_unstable),
                    str(r.encirclements),
                    str(r.closed_loop_unstable),
                ]
            )
        widths = [max(len(row[i]) for row in rows) for i in range(len(head))]
        lines = ["  ".join(c.rjust(w) for c, w in zip(row, widths)) for row in rows]
        m = self.multiloop
        lines += [
            "",
            f"{self.note()}",
            f"multi-loop disk margin at the plant input (u_1, u_2): alpha = {fmt(m['disk_margin'])}, "
            f"gain {fmt(m['disk_gain_margin_db'])} dB, phase {fmt(m['disk_phase_margin_deg'])} deg",
            f"  ({m['what']})",
            "GM up/low: factors of L (phase crossovers); DM: delay margin; P: poles of L right of the "
            "contour Re s = sigma; N: clockwise encirclements of -1; Z = N + P closed-loop poles there",
        ]
        return "\n".join(lines)

    def to_dict(self) -> dict:
        """JSON-ready numbers (without the systems)."""

        def clean(v):
            if isinstance(v, dict):
                return {k: clean(x) for k, x in v.items() if k != "L"}
            if isinstance(v, (list, tuple, np.ndarray)):
                return [clean(x) for x in v]
            if isinstance(v, (float, np.floating)):
                return float(v) if math.isfinite(v) else str(float(v))
            if isinstance(v, np.integer):
                return int(v)
            return v

        loops = []
        for r in self.loops:
            d = {k: getattr(r, k) for k in r.__dataclass_fields__ if k != "L"}
            d["closed_loop_unstable"] = r.closed_loop_unstable
            loops.append(clean(d))
        return {
            "controller": self.controller,
            "stable": self.stable,
            "closed_loop_max_real": self.closed_loop_max_real,
            "note": self.note(),
            "loops": loops,
            "multiloop": clean(self.multiloop),
        }

    def plot(self, directory) -> list:
        """Bode and Nyquist plots of every loop as PNG files in ``directory`` (pvtol.interface.figures.margins).

        Returns
        -------
        list of pathlib.Path
            The files written: ``bode_<c>_<point>.png`` and ``nyquist_<c>_<point>.png``.
        """
        from ..interface.figures.margins import plot_margins  # the hand-off to the interface (docs/architecture.md)

        return plot_margins(self, directory)


def fmt(v) -> str:
    if v is None:
        return "-"
    v = float(v)
    return f"{v:.4g}" if math.isfinite(v) else str(v)


def open_loop(closed: control.StateSpace, points) -> control.StateSpace:
    """The loop transfer function L (square, negative feedback) broken at ``points`` of a closed loop.

    Parameters
    ----------
    closed : control.StateSpace
        ``statespace('closed_loop_<c>')``: inputs include ``w_<point>``, outputs the commands ``<point>``.
    points : list of str
        Break points (``BREAK_POINTS``); several at once give the MIMO loop.

    Returns
    -------
    control.StateSpace
        L with c = -L w once the points are cut (every other loop closed).
    """
    import control

    points = list(points)
    for pt in points:
        if pt not in BREAK_POINTS:
            raise InputError(f"unknown break point {pt!r}; allowed: {', '.join(BREAK_POINTS)}")
    T = closed[points, [f"w_{pt}" for pt in points]]
    L = -control.feedback(T, np.eye(len(points)))
    return control.ss(
        L.A, L.B, L.C, L.D, states=closed.state_labels, inputs=[f"w_{pt}" for pt in points], outputs=points
    )


def _nyquist(L: control.StateSpace, closed_poles) -> tuple:
    """(P, N, sigma): the Nyquist count of L on the contour Re s = sigma.

    The multiple pole of L at the origin comes out of floating point as a cluster
    of radius ~1e-3, so the contour on the imaginary axis would cross it; the
    contour Re s = sigma > ORIGIN_RADIUS leaves it to the left, as the usual
    indentation does. sigma is below every other open- and closed-loop pole of
    positive real part, so Z = N + P counts the unstable closed-loop poles.
    """
    import control

    ol = np.linalg.eigvals(L.A)
    candidates = [z.real for z in np.concatenate([ol, closed_poles]) if abs(z) > ORIGIN_RADIUS and z.real > 0]
    sigma = min([0.1] + [0.5 * c for c in candidates])
    if sigma <= ORIGIN_RADIUS:
        raise InputError(
            f"a pole of real part {2 * sigma:.3g} lies within the origin cluster's scale; "
            "the shifted Nyquist count cannot separate it"
        )
    shifted = control.ss(L.A - sigma * np.eye(L.nstates), L.B, L.C, L.D)
    resp = control.nyquist_response(
        shifted, omega=np.concatenate([[0.0], np.logspace(-4, 4, 8000)]), warn_encirclements=False
    )
    return int(np.sum(ol.real > sigma)), int(resp.count), sigma


def loop_margins(closed: control.StateSpace, loop: str, point: str, stable: bool) -> LoopMargins:
    """The margins of one loop broken at ``point`` (see ``LoopMargins``)."""
    import control

    L = open_loop(closed, [point])
    resp = L.frequency_response(OMEGA)
    mag, phase = resp.magnitude.ravel(), np.degrees(resp.phase.ravel())
    gm, pm, sm, wpc, wgc, _ = control.stability_margins((mag, phase, OMEGA), returnall=True)
    gm, pm, wpc, wgc = (np.atleast_1d(np.asarray(v, dtype=float)) for v in (gm, pm, wpc, wgc))
    upper = float(gm[gm > 1].min()) if np.any(gm > 1) else math.inf
    lower = float(gm[gm < 1].max()) if np.any(gm < 1) else 0.0
    if pm.size:
        i = int(np.argmin(np.abs(pm)))
        phase_margin, crossover = float(pm[i]), float(wgc[i])
        delay = float(np.min(np.radians(np.mod(pm, 360.0)) / wgc))
    else:
        phase_margin, crossover, delay = math.inf, math.nan, math.inf
    if stable:
        dm, dgm, dpm = (float(v) for v in control.disk_margins(L, OMEGA))
    else:
        dm = dgm = dpm = 0.0
    P, N, sigma = _nyquist(L, np.linalg.eigvals(closed.A))
    return LoopMargins(
        loop,
        point,
        L,
        upper,
        lower,
        phase_margin,
        crossover,
        delay,
        float(np.min(np.abs(1 + mag * np.exp(1j * np.radians(phase))))),
        dm,
        dgm,
        dpm,
        P,
        N,
        sigma,
        {
            "w_pc": wpc.tolist(),
            "gain_margins": gm.tolist(),
            "w_gc": wgc.tolist(),
            "phase_margins": pm.tolist(),
            "stability_margins": np.atleast_1d(sm).tolist(),
        },
    )


def margins(
    controller="adrc",
    *,
    implementation=None,
    parameters=None,
    model_parameters=None,
    gains_override=None,
    generated=None,
    **shorthand,
) -> MarginsResult:
    """Gain, phase, delay and disk margins of every loop of an ADRC variant at hover.

    See the module docstring for where each loop is broken. The multi-loop disk
    margin is ``control.disk_margins`` of the 2x2 loop at the plant input
    (u_1, u_2), which for a MIMO loop bounds the structured singular value of
    S - I/2 over independent complex disk perturbations in both channels at
    once (slycot's ab13md upper bound): the simultaneous margin, never larger
    than the loop-at-a-time margins of u_1 and u_2.

    Parameters
    ----------
    controller : {'adrc', 'adrc-printed'}
        The sliding-mode controllers raise a ValueError: margins of the
        linearization do not apply to a discontinuous law.
    implementation : pvtol.Implementation, optional
        Default ``[implementation]`` of design.toml. The margins are those of the continuous
        loop: an implementation with a sample period or actuator lags is refused (ValueError
        saying what to use instead: ``pvtol.analyze`` and ``pvtol.stability_boundary`` give that
        loop's spectral radius and its largest stable period, delay and lag).
    parameters : dict or sequence, optional
        The plant's parameters (see ``parameter_names``); defaults from assumptions.toml.
    model_parameters : dict or sequence, optional
        The controller's model of the parameters; default: the same as ``parameters``.
    gains_override : dict, optional
        {gain name: value} replacing entries of the default ``k``.
    generated : pvtol.Generated, optional
        Another generated/ directory.
    **shorthand
        The implementation's fields loose, as for ``pvtol.analyze``.

    Returns
    -------
    MarginsResult
    """
    import control

    from ..core.generated import default_generated
    from ..core.options import options

    why = not_applicable(controller)
    if why:
        raise InputError(why)
    gen = generated or default_generated()
    _, impl = options(
        gen, None, implementation, shorthand, "margins", simulated=False, allowed=implementation_model.KEYWORDS
    )
    if not impl.ideal or any(impl.actuator_lag):
        raise InputError(
            f"implementation = {impl!r}: margins are computed for the continuous loop only; for the "
            "sampled loop or actuator lags use pvtol.analyze(..., implementation=...) (spectral "
            "radius, equivalent abscissa) and pvtol.stability_boundary (the largest stable sample "
            "period, delay or lag)"
        )
    closed = statespace(
        f"closed_loop_{controller.replace('-', '_')}",
        parameters=parameters,
        gains_override=gains_override,
        generated=gen,
        model_parameters=model_parameters,
    )
    max_real = float(np.linalg.eigvals(closed.A).real.max())
    stable = max_real < 0
    loops = [loop_margins(closed, loop, point, stable) for loop, point in LOOPS]
    Lu = open_loop(closed, ["u_1", "u_2"])
    if stable:
        dm, dgm, dpm = (float(v) for v in control.disk_margins(Lu, OMEGA))
    else:
        dm = dgm = dpm = 0.0
    multiloop = {
        "disk_margin": dm,
        "disk_gain_margin_db": dgm,
        "disk_phase_margin_deg": dpm,
        "L": Lu,
        "what": "control.disk_margins of the 2x2 L at (u_1, u_2): mu upper bound (slycot ab13md), "
        "independent simultaneous disk perturbations of u_1 and u_2, skew 0",
    }
    return MarginsResult(controller, max_real, loops, multiloop)
