"""Figures equivalent to the paper's Figures 5-16, ADRC and SMC overlaid."""

from __future__ import annotations

from pathlib import Path

import matplotlib
import numpy as np

from ...contract.errors import InputError

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from ...core.units import label as unit_label

STYLES = {
    "adrc": dict(ls="-", color="C0"),
    "adrc-printed": dict(ls=":", color="C2"),
    "smc": dict(ls="-.", color="C3"),
    "smc-printed": dict(ls="--", color="C1"),
}
LABELS = {
    "adrc": "ADRC (proposed)",
    "adrc-printed": "ADRC, (41) as printed",
    "smc": "sliding mode",
    "smc-printed": "sliding mode, (56)-(57) as printed",
}


def label(controller, gains=None) -> str:
    """A curve's label: the controller's (design.toml's gains), or ``gains`` (e.g. a gains file's name) in it."""
    text = LABELS.get(controller, controller)
    return text if gains is None else f"{text.removesuffix(' (proposed)')} (gains: {gains})"


def _plot(ax, results, getter, ylabel, labels=None):
    for i, r in enumerate(results):
        y = getter(r)
        if y is not None:
            style = dict(STYLES.get(r.controller, {}))
            if labels is not None and any(q.controller == r.controller for q in results[:i]):
                style["color"] = f"C{4 + i}"  # a second variant of one controller: its own colour
            ax.plot(r.t, y, label=label(r.controller) if labels is None else labels[i], lw=1.0, **style)
    ax.set_xlabel(unit_label("t"))
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)


#: a control input chatters when its non-zero increments change sign more often than this fraction of the time:
#: smc and smc-printed 1.0 (u_1 and u_2, with or without wind), adrc and adrc-printed at most 0.10 (wind seeds 1, 2)
CHATTER_FRACTION = 0.5
#: the running mean and min/max envelope of a chattering input: over windows of this length (s)
ENVELOPE_WINDOW = 0.5
#: the inset that shows a chattering input's switching: this long (s)
INSET_WINDOW = 0.2


def chatters(u) -> bool:
    """True when ``u`` switches like a sliding-mode input: its increments change sign on most steps."""
    du = np.diff(np.asarray(u, dtype=float))
    du = du[np.isfinite(du) & (du != 0)]
    return du.size > 10 and np.mean(np.sign(du[1:]) != np.sign(du[:-1])) > CHATTER_FRACTION


def _windows(t, u, window):
    """Running mean, min and max of ``u`` over centred windows of ``window`` seconds."""
    dt = (t[-1] - t[0]) / max(len(t) - 1, 1)
    n = max(1, min(len(u), int(round(window / dt)) if dt > 0 else 1))
    pad = np.pad(u, (n // 2, n - 1 - n // 2), mode="edge")
    view = np.lib.stride_tricks.sliding_window_view(pad, n)
    return view.mean(axis=1), view.min(axis=1), view.max(axis=1)


def _switching_window(t, u, window):
    """Start time of the ``window``-second stretch of ``u`` with the most switches (the earliest of equals)."""
    du = np.diff(u)
    flips = np.concatenate([[0], (np.sign(du[1:]) * np.sign(du[:-1]) < 0).astype(int), [0]])
    dt = (t[-1] - t[0]) / max(len(t) - 1, 1)
    n = max(1, int(round(window / dt)))
    counts = np.convolve(flips, np.ones(n, dtype=int), mode="valid")
    i = int(np.argmax(counts))
    return float(t[min(i, len(t) - 1)])


def applied_input(r, i: str):
    """u_i as the plant received it where the implementation's limits or lags make it differ from the command
    (``r.u``; ``r.signals`` holds the command), else None."""
    impl = getattr(r, "implementation", None)
    if impl is None or impl.ideal or not (impl.limited or any(impl.actuator_lag)):
        return None
    applied = np.asarray(r.u[:, int(i) - 1], dtype=float)
    return None if np.array_equal(applied, np.asarray(r.signals[f"u_{i}"], dtype=float)) else applied


def _plot_input(ax, r, i: str, labels=None):
    """Panel of u_i of one run; a chattering input as its running mean in its min/max envelope, plus an inset.

    Where limits or lags act (``applied_input``), the command and what the plant received, each labelled.
    """
    u = np.asarray(r.signals[f"u_{i}"], dtype=float)
    ylabel = unit_label(f"u_{i}", f"$u_{i}$")
    applied = applied_input(r, i)
    if applied is not None:
        name = label(r.controller) if labels is None else labels[0]
        _plot(ax, [r], _sig(f"u_{i}"), ylabel, [f"{name}: commanded"])
        ax.plot(r.t, applied, color="k", lw=0.9, ls="--", label="applied (after the actuators' limits and lags)")
        ax.set_title(r.implementation.describe(), fontsize=6)
        ax.legend(fontsize=7)
        return
    if not chatters(u):
        _plot(ax, [r], _sig(f"u_{i}"), ylabel, labels)
        return
    t = np.asarray(r.t, dtype=float)
    color = STYLES.get(r.controller, {}).get("color", "C3")
    mean, lo, hi = _windows(t, u, ENVELOPE_WINDOW)
    ax.fill_between(t, lo, hi, color=color, alpha=0.18, lw=0, label=f"min .. max over {ENVELOPE_WINDOW:g} s")
    _plot(ax, [r], lambda _: mean, ylabel, labels)  # the run's curve (its label as every other): the running mean
    t0 = _switching_window(t, u, INSET_WINDOW)
    ax.axvspan(t0, t0 + INSET_WINDOW, color="k", alpha=0.15, lw=0)
    ax.set_title(
        f"chattering: mean over {ENVELOPE_WINDOW:g} s in its min .. max band; inset: the shaded {INSET_WINDOW:g} s",
        fontsize=7,
    )
    bottom, top = float(np.nanmin(lo)), float(np.nanmax(hi))
    if np.isfinite(bottom) and np.isfinite(top):  # head room: legend and inset above the band
        span = top - bottom or 1.0
        ax.set_ylim(bottom - 0.05 * span, top + 0.9 * span)
    ax.legend(fontsize=7, loc="upper left")
    inset = ax.inset_axes([0.56, 0.6, 0.42, 0.32])
    keep = (t >= t0) & (t <= t0 + INSET_WINDOW)
    inset.step(t[keep], u[keep], where="post", color=color, lw=0.8)
    inset.set_title(f"switching, t = {t0:.2f} .. {t0 + INSET_WINDOW:.2f} s", fontsize=6)
    inset.set_xlabel(unit_label("t"), fontsize=6, labelpad=1)
    inset.set_ylabel(ylabel, fontsize=6, labelpad=1)
    inset.tick_params(labelsize=6)
    inset.grid(True, alpha=0.3)


def _sig(name):
    return lambda r: r.signals.get(name)


def _state(name):
    """The plant state ``name`` of a result (by its name, not its position)."""
    return lambda r: r.x[:, r.state_names.index(name)]


# every axis with its unit (pvtol/core/units.py): O_F1 is the observation error of the flat output
# F = theta - x/l_p (36), an angle (rad); O_F3 that of F'' (rad/s^2)
FIGURES = [
    ("fig05_alpha", "Behaviour of alpha", _state("alpha"), unit_label("alpha", r"$\alpha$")),
    (
        "fig06_int_alpha_sq",
        "Integral square of alpha (the same index for every controller)",
        lambda r: r.integrals["int_alpha_sq"],
        unit_label("int_alpha_sq", r"$\int \alpha^2 dt$"),
    ),
    ("fig07_u2", "u2 and its integral square", None, None),
    ("fig08_y", "Height y with y_d", None, None),
    ("fig09_ey", "Tracking error e_y", _sig("e_y"), unit_label("e_y", r"$e_y$")),
    ("fig10_u1", "u1 and its integral square", None, None),
    ("fig11_x", "Horizontal position x", _state("x_v"), unit_label("x_v", r"$x_v$")),
    ("fig12_theta", "Pendulum angle theta", _state("theta"), unit_label("theta", r"$\theta$")),
    ("fig13_O_alpha", "Observation error O_alpha", _sig("O_alpha"), unit_label("O_alpha", r"$O_\alpha$")),
    ("fig14_O_y", "Observation error O_y", _sig("O_y"), unit_label("O_y", r"$O_y$")),
    ("fig15_O_F3", "Observation error O_F3", _sig("O_F3"), unit_label("O_F3", r"$O_{F_3}$")),
    (
        "fig16_O_F1",
        "Observation error O_F1 (the paper's O_F5 is not defined in its text)",
        _sig("O_F1"),
        unit_label("O_F1", r"$O_{F_1}$"),
    ),
]


def write_figures(results, out_dir, title_suffix="", labels=None) -> list[Path]:
    """Write the PNG figures for ``results`` into ``out_dir``.

    Parameters
    ----------
    results : list of SimulationResult
        One run per controller, overlaid (Figures 7 and 10: one u panel each).
    out_dir : path-like
    title_suffix : str
    labels : list of str, optional
        One label per result (e.g. ``label("adrc", "tuned.toml")``); default ``label(r.controller)``.

    Returns
    -------
    list of Path
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for stem, title, getter, ylabel in FIGURES:
        if stem in ("fig07_u2", "fig10_u1"):
            i = "2" if stem == "fig07_u2" else "1"
            n = len(results)  # one panel of u_i per controller, then every integral together
            fig, axes = plt.subplots(1, n + 1, figsize=(4.3 * (n + 1), 4.2), squeeze=False)
            for j, (ax, r) in enumerate(zip(axes[0][:n], results)):
                _plot_input(ax, r, i, None if labels is None else [labels[j]])
            _plot(
                axes[0][n],
                results,
                lambda r, i=i: r.integrals[f"int_u{i}_sq"],
                unit_label(f"int_u{i}_sq", rf"$\int u_{i}^2 dt$"),
                labels,
            )
        elif stem == "fig08_y":
            fig, ax = plt.subplots(figsize=(7, 3.4))
            _plot(ax, results, _state("y_v"), unit_label("y_v", r"$y_v$"), labels)
            ax.plot(results[0].t, results[0].signals["y_d"], "k--", lw=0.8, label=r"$y_d$")
            ax.legend(fontsize=8)
        else:
            fig, ax = plt.subplots(figsize=(7, 3.4))
            _plot(ax, results, getter, ylabel, labels)
        fig.suptitle(title + title_suffix, fontsize=10)
        fig.tight_layout()
        path = out_dir / f"{stem}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths


#: what ``plot_run`` draws by default: plant states and inputs
RUN_PANELS = ("y_v", "x_v", "alpha", "theta", "u_1", "u_2")


def plot_run(result, path=None, panels=RUN_PANELS):
    """One run (a SimulationResult) as a column of panels against t: plant states by their names, signals (the
    controller's outputs: u_1, u_2, y_d, O_alpha, ...) by theirs, each with its unit; u_i with what the plant
    received where limits or lags act. Saved as a PNG at ``path`` if given. Returns the matplotlib Figure.

    Parameters
    ----------
    result : pvtol.SimulationResult
    path : str or Path, optional
    panels : sequence of str
        State names (``result.state_names``) or signal names (``result.signals``).
    """
    unknown = [p for p in panels if p not in result.state_names and p not in result.signals]
    if unknown:
        raise InputError(
            f"panels: unknown name(s) {', '.join(map(repr, unknown))}; allowed: the states "
            f"{', '.join(result.state_names)} and the signals {', '.join(result.signals)}"
        )
    fig, axes = plt.subplots(len(panels), 1, figsize=(7, 1.9 * len(panels)), sharex=True, squeeze=False)
    for ax, name in zip(axes[:, 0], panels):
        if name in ("u_1", "u_2"):
            _plot_input(ax, result, name[-1])
        elif name in result.state_names:
            _plot(ax, [result], _state(name), unit_label(name))
            if name == "y_v" and "y_d" in result.signals:
                ax.plot(result.t, result.signals["y_d"], "k--", lw=0.8, label=r"$y_d$")
                ax.legend(fontsize=7)
        else:
            _plot(ax, [result], _sig(name), unit_label(name))
        if ax is not axes[-1, 0]:
            ax.set_xlabel("")
    what = result.implementation.describe() if result.implementation is not None else ""
    fig.suptitle(
        f"{label(result.controller)}"
        + (f"; {result.divergence}" if result.divergence else "")
        + (f"\n{what}" if what else ""),
        fontsize=9,
    )
    fig.tight_layout()
    if path is not None:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=110)
    return fig


def chattering_figure(path, seed=1, rates=(100, 500), window=(14.0, 14.1)) -> Path:
    """u_2 of smc on the plateau, continuous and sampled at ``rates`` Hz (pvtol.studies.vehicle): one PNG.

    The continuous sign law switches where the sliding variable crosses zero inside the RK4 stages;
    a sampled one holds each sign over a period and switches at the sample rate.
    """
    from ...studies.monte_carlo import run_seed
    from ...studies.simulation import simulate
    from ...studies.vehicle import DT

    fig, axes = plt.subplots(len(rates) + 1, 1, figsize=(8, 1.8 * (len(rates) + 1)), sharex=True)
    for ax, rate in zip(axes, (None, *rates)):
        kw = {} if rate is None else {"sample_period": 1 / rate}
        r = simulate("smc", wind_seed=run_seed(seed, 0), dt=DT, **kw)
        on = (r.t >= window[0]) & (r.t <= window[1])
        ax.step(r.t[on], r.u[on, 1], where="post", lw=0.8)
        ax.set_ylabel("u_2 (N m)")
        ax.set_title("continuous (every RK4 stage)" if rate is None else f"sampled at {rate:g} Hz", fontsize=9)
    axes[-1].set_xlabel("t (s)")
    fig.suptitle(f"smc: the sign law's u_2, dt = {DT:g} s, crosswind run_seed({seed}, 0)", fontsize=10)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
