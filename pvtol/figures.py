"""Figures equivalent to the paper's Figures 5-16, ADRC and SMC overlaid."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

STYLES = {"adrc": dict(ls="-", color="C0"), "adrc-printed": dict(ls=":", color="C2"), "smc": dict(ls="-.", color="C3"),
          "smc-printed": dict(ls="--", color="C1")}
LABELS = {"adrc": "ADRC (proposed)", "adrc-printed": "ADRC, (41) as printed", "smc": "sliding mode",
          "smc-printed": "sliding mode, (56)-(57) as printed"}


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
    ax.set_xlabel("t (s)")
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)


def _sig(name):
    return lambda r: r.signals.get(name)


def _state(name):
    """The plant state ``name`` of a result (by its name, not its position)."""
    return lambda r: r.x[:, r.state_names.index(name)]


FIGURES = [
    ("fig05_alpha", "Behaviour of alpha", _state("alpha"), r"$\alpha$ (rad)"),
    ("fig06_int_alpha_sq", "Integral square of alpha (the same index for every controller)",
     lambda r: r.integrals["int_alpha_sq"], r"$\int \alpha^2 dt$"),
    ("fig07_u2", "u2 and its integral square", None, None),
    ("fig08_y", "Height y with y_d", None, None),
    ("fig09_ey", "Tracking error e_y", _sig("e_y"), r"$e_y$ (m)"),
    ("fig10_u1", "u1 and its integral square", None, None),
    ("fig11_x", "Horizontal position x", _state("x_v"), r"$x_v$ (m)"),
    ("fig12_theta", "Pendulum angle theta", _state("theta"), r"$\theta$ (rad)"),
    ("fig13_O_alpha", "Observation error O_alpha", _sig("O_alpha"), r"$O_\alpha$"),
    ("fig14_O_y", "Observation error O_y", _sig("O_y"), r"$O_y$"),
    ("fig15_O_F3", "Observation error O_F3", _sig("O_F3"), r"$O_{F_3}$"),
    ("fig16_O_F1", "Observation error O_F1 (the paper's O_F5 is not defined in its text)", _sig("O_F1"), r"$O_{F_1}$"),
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
            fig, axes = plt.subplots(1, n + 1, figsize=(4.3 * (n + 1), 3.4), squeeze=False)
            for j, (ax, r) in enumerate(zip(axes[0][:n], results)):
                _plot(ax, [r], _sig(f"u_{i}"), f"$u_{i}$", None if labels is None else [labels[j]])
            _plot(axes[0][n], results, lambda r: r.integrals[f"int_u{i}_sq"], rf"$\int u_{i}^2 dt$", labels)
        elif stem == "fig08_y":
            fig, ax = plt.subplots(figsize=(7, 3.4))
            _plot(ax, results, _state("y_v"), r"$y_v$ (m)", labels)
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
