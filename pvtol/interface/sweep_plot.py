"""Figures of a sweep's dataset: heatmaps (or curves) of each index over the axes, and its distributions.

For each controller and each index: with two or more axes, a heatmap of the
per-point median over the first two axes (the median over the points of the
other axes, as the title says); with one axis, the median and the p5-p95
band against it. A heatmap of the fraction of diverged runs goes beside
them. For each index, the distribution of its per-run values, one box per
point (a histogram per controller when there are more than 40 points).
Statistics are over the runs that completed the horizon, as in the summary.
"""

from __future__ import annotations

import json

from ..studies.monte_carlo import FLAGS
from ..studies.sweeps.store import read_sweep, sweep_directory

MAX_BOXES = 40


def _index_columns(summary, runs):
    skip = set(FLAGS)
    return [c for c in runs.columns if c not in skip and runs[c].dtype.kind == "f"
            and f"{c}_p50" in summary.columns]


def plot_sweep(out, fingerprint=None) -> list:
    """Write the sweep's figures as PNGs into ``<sweep directory>/plots``.

    Parameters
    ----------
    out : str or os.PathLike
        The sweep's output directory (``--out``) or one of its sub-directories.
    fingerprint : str, optional
        Which sweep of the directory (default: the last one run).

    Returns
    -------
    list of pathlib.Path
        The files written.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d = sweep_directory(out, fingerprint)
    summary = read_sweep(d, summary=True)
    runs = read_sweep(d)
    spec = json.loads((d / "spec.json").read_text())["spec"]
    axes = [a["name"] for a in spec["axes"]]
    axes = [a for a in axes if summary[a].nunique() > 1]
    indices = [c for c in _index_columns(summary, runs) if c not in axes]
    target = d / "plots"
    target.mkdir(exist_ok=True)
    written = []

    def save(fig, name):
        path = target / f"{name}.png"
        fig.tight_layout()
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)

    summary = summary.assign(diverged_fraction=summary["diverged"] / summary["runs"])
    for c, sc in summary.groupby("controller", sort=False):
        for key, col in [(k, f"{k}_p50") for k in indices] + [("diverged", "diverged_fraction")]:
            if sc[col].isna().all():
                continue  # an index this controller does not define
            what = "fraction of runs diverged" if key == "diverged" else f"median {key} (completed runs)"
            if len(axes) >= 2:
                rest = axes[2:]
                grid = sc.groupby([axes[1], axes[0]])[col].median().unstack()
                fig, ax = plt.subplots(figsize=(6, 4.5))
                im = ax.imshow(grid.to_numpy(), origin="lower", aspect="auto", cmap="viridis")
                ax.set_xticks(range(grid.shape[1]), [f"{v:.4g}" for v in grid.columns], rotation=45)
                ax.set_yticks(range(grid.shape[0]), [f"{v:.4g}" for v in grid.index])
                ax.set_xlabel(axes[0])
                ax.set_ylabel(axes[1])
                fig.colorbar(im, ax=ax, label=key)
                ax.set_title(f"{c}: {what}" + (f"\nmedian over {', '.join(rest)}" if rest else ""), fontsize=9)
                save(fig, f"heatmap_{c}_{key}")
            elif len(axes) == 1:
                g = sc.sort_values(axes[0])
                fig, ax = plt.subplots(figsize=(6, 4))
                ax.plot(g[axes[0]], g[col], "o-", label="median" if key != "diverged" else "diverged")
                if key != "diverged":
                    ax.fill_between(g[axes[0]], g[f"{key}_p5"], g[f"{key}_p95"], alpha=0.3, label="p5 .. p95")
                ax.set_xlabel(axes[0])
                ax.set_ylabel(key)
                ax.legend()
                ax.set_title(f"{c}: {what}", fontsize=9)
                save(fig, f"curve_{c}_{key}")
    ok = runs[~runs["diverged"]]
    for key in indices:
        fig, ax = plt.subplots(figsize=(max(6, min(14, 0.3 * len(summary))), 4))
        if len(summary) <= MAX_BOXES:
            groups = [(p, g[key].dropna().to_numpy()) for p, g in ok.groupby("point")]
            groups = [(p, v) for p, v in groups if v.size]
            if not groups:
                plt.close(fig)
                continue
            ax.boxplot([v for _, v in groups], whis=(5, 95), showfliers=False)
            if len(groups) <= 12:  # label each box with its controller and coordinates
                rows = summary.set_index("point")
                labels = ["\n".join([rows.at[p, "controller"], *[f"{a}={rows.at[p, a]:.3g}" for a in axes]])
                          for p, _ in groups]
                ax.set_xticks(range(1, len(groups) + 1), labels, fontsize=7)
            else:
                ax.set_xticks(range(1, len(groups) + 1), [str(p) for p, _ in groups])
                ax.set_xlabel("point (summary.parquet gives its controller and coordinates)")
        else:
            for c, g in ok.groupby("controller", sort=False):
                v = g[key].dropna().to_numpy()
                if v.size:
                    ax.hist(v, bins=60, alpha=0.5, label=c, density=True)
            ax.set_xlabel(key)
            ax.legend()
        ax.set_ylabel(key if len(summary) <= MAX_BOXES else "density")
        ax.set_title(f"{key} per run (completed runs; boxes p25..p75, whiskers p5..p95)", fontsize=9)
        save(fig, f"distribution_{key}")
    return written
