"""Figures of the stability maps (pvtol.studies.map_grid.StabilityMap): heatmaps, curves, and their files."""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.colors import TwoSlopeNorm

from ...core.units import label as unit_label


def plot_map(result, path) -> Path:
    """A heatmap (2 axes) or a curve (1 axis) of a StabilityMap's values, the contour value = 0 of a linear map,
    the nominal point; the axes and the colour bar with their units. Returns ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    names = list(result.axes)
    title = (
        f"{result.controller}: largest real part of the closed-loop eigenvalues at hover"
        if result.linear
        else f"{result.controller}: {result.method}"
    )
    if result.quantity == "equivalent_abscissa":
        title = f"{result.controller}: equivalent abscissa log(rho)/T_s of the sampled-data loop at hover"
    if result.implementation is not None and not result.implementation.ideal:
        title += f"\n{result.implementation.describe()}"
    if result.vary:
        title += {
            "both": "\n(plant and controller's model varied together: redesigned at each point)",
            "plant": "\n(plant varied, controller at its design)",
            "model": "\n(controller's model varied, plant fixed)",
        }[result.vary]
    finite = result.values[np.isfinite(result.values)]
    if len(names) == 1:
        fig, ax = plt.subplots(figsize=(7, 4))
        x = result.axes[names[0]]
        ax.plot(x, result.values, "C0-")
        if result.linear:
            ax.axhline(0.0, color="k", lw=0.8)
            ax.fill_between(
                x, 0, 1, where=result.stable, transform=ax.get_xaxis_transform(), color="C2", alpha=0.12, label="stable"
            )
        ax.set_xlabel(unit_label(names[0]))
        ax.set_ylabel(result.label)
        if names[0] in result.log:
            ax.set_xscale("log")
        if names[0] in result.nominal:
            ax.axvline(result.nominal[names[0]], color="k", ls="--", lw=0.8, label="nominal")
        if ax.get_legend_handles_labels()[0]:  # a nonlinear map off the nominal point has nothing to label
            ax.legend(fontsize=8)
    else:
        fig, ax = plt.subplots(figsize=(7, 5.5))
        x, y = result.axes[names[0]], result.axes[names[1]]
        vmin = float(finite.min()) if finite.size else -1.0
        vmax = float(finite.max()) if finite.size else 1.0
        if result.linear:
            norm = TwoSlopeNorm(vcenter=0.0, vmin=min(vmin, -1e-6), vmax=max(vmax, 1e-6))
            mesh = ax.pcolormesh(x, y, result.values.T, cmap="RdBu_r", norm=norm, shading="nearest")
        else:
            mesh = ax.pcolormesh(x, y, result.values.T, cmap="viridis", shading="nearest")
        bar = fig.colorbar(mesh, ax=ax, label=result.label)
        if result.linear:  # the two halves of the diverging scale have their own ranges: tick both
            lo, hi = norm.vmin, norm.vmax
            bar.set_ticks([lo, lo / 2, 0.0, hi / 2, hi])
            bar.set_ticklabels([f"{v:.3g}" for v in (lo, lo / 2, 0.0, hi / 2, hi)])
        if result.linear and finite.size and finite.min() < 0 < finite.max():
            cs = ax.contour(x, y, result.values.T, levels=[0.0], colors="k", linewidths=1.2)
            ax.clabel(cs, fmt={0.0: f"{result.quantity} = 0"}, fontsize=8)
        if all(n in result.nominal for n in names):
            ax.plot(result.nominal[names[0]], result.nominal[names[1]], "k*", ms=12, label="nominal design")
            ax.legend(fontsize=8, loc="best")
        ax.set_xlabel(unit_label(names[0]))
        ax.set_ylabel(unit_label(names[1]))
        if names[0] in result.log:
            ax.set_xscale("log")
        if names[1] in result.log:
            ax.set_yscale("log")
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def write_map(result, out_dir) -> list:
    """The PNG, the CSV and the JSON of ``result`` in ``out_dir``, named by ``result.stem`` (everything that
    tells this map from another). Returns the paths."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    stem = result.stem
    paths = [plot_map(result, out_dir / f"{stem}.png"), result.to_csv(out_dir / f"{stem}.csv")]
    (out_dir / f"{stem}.json").write_text(json.dumps(result.to_json(), indent=2) + "\n")
    paths.append(out_dir / f"{stem}.json")
    return paths
