"""Figures of a sweep's dataset: heatmaps (or curves) of each index over the axes, and its distributions.

For each controller and each index: with two or more axes, a heatmap of the
per-point median over the first two axes (the median over the points of the
other axes, as the title says); with one axis, the median and the p5-p95
band against it. A heatmap of the fraction of diverged runs goes beside
them. For each index, the distribution of its per-run values, one box per
point (a histogram per controller when there are more than 40 points), each
box labelled with its controller and coordinates; the runs that diverged
(which have no index) are marked at the top of their box with their count,
and counted in the title. Statistics are over the runs that completed the
horizon, as in the summary. Every axis carries its unit (pvtol/core/units.py).
"""

from __future__ import annotations

import json

from ...core.units import label as unit_label
from ...studies.monte_carlo import FLAGS
from ...studies.sweeps.store import read_sweep, sweep_directory

MAX_BOXES = 40


def _index_columns(summary, runs):
    skip = set(FLAGS)
    return [c for c in runs.columns if c not in skip and runs[c].dtype.kind == "f" and f"{c}_p50" in summary.columns]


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
    verdicts = [("diverged", "diverged_fraction")]
    if "unsettled" in summary:  # a sweep written before the settled index has no such count
        summary = summary.assign(unsettled_fraction=(summary["diverged"] + summary["unsettled"]) / summary["runs"])
        verdicts.append(("settled", "unsettled_fraction"))
    whats = {"diverged": "fraction of runs diverged", "settled": "fraction of runs diverged or not settled"}
    for c, sc in summary.groupby("controller", sort=False):
        for key, col in [(k, f"{k}_p50") for k in indices] + verdicts:
            if sc[col].isna().all():
                continue  # an index this controller does not define
            verdict = key in whats
            what = whats.get(key, f"median {key} (completed runs)")
            if len(axes) >= 2:
                rest = axes[2:]
                grid = sc.groupby([axes[1], axes[0]])[col].median().unstack()
                fig, ax = plt.subplots(figsize=(6, 4.5))
                im = ax.imshow(grid.to_numpy(), origin="lower", aspect="auto", cmap="viridis")
                ax.set_xticks(range(grid.shape[1]), [f"{v:.4g}" for v in grid.columns], rotation=45)
                ax.set_yticks(range(grid.shape[0]), [f"{v:.4g}" for v in grid.index])
                ax.set_xlabel(unit_label(axes[0]))
                ax.set_ylabel(unit_label(axes[1]))
                fig.colorbar(im, ax=ax, label=unit_label(col, what) if verdict else unit_label(key))
                ax.set_title(f"{c}: {what}" + (f"\nmedian over {', '.join(rest)}" if rest else ""), fontsize=9)
                save(fig, f"heatmap_{c}_{key}")
            elif len(axes) == 1:
                g = sc.sort_values(axes[0])
                fig, ax = plt.subplots(figsize=(6, 4))
                ax.plot(g[axes[0]], g[col], "o-", label=what if verdict else "median")
                if not verdict:
                    ax.fill_between(g[axes[0]], g[f"{key}_p5"], g[f"{key}_p95"], alpha=0.3, label="p5 .. p95")
                ax.set_xlabel(unit_label(axes[0]))
                ax.set_ylabel(unit_label(col, what) if verdict else unit_label(key))
                ax.legend()
                ax.set_title(f"{c}: {what}", fontsize=9)
                save(fig, f"curve_{c}_{key}")
    ok = runs[~runs["diverged"]]
    rows = summary.set_index("point")
    n_runs, n_diverged = int(summary["runs"].sum()), int(summary["diverged"].sum())

    def point_label(p, sep):
        return sep.join([str(rows.at[p, "controller"]), *[f"{a}={rows.at[p, a]:.3g}" for a in axes]])

    for key in indices:
        fig, ax = plt.subplots(figsize=(max(6, min(14, 0.8 * len(summary))), 4.5))
        diverged_note = f"{n_diverged} of {n_runs} runs diverged"
        if len(summary) <= MAX_BOXES:
            points = list(rows.index)
            values = {p: g[key].dropna().to_numpy() for p, g in ok.groupby("point")}
            shown = [p for p in points if values.get(p) is not None and values[p].size]
            if not shown and not n_diverged:
                plt.close(fig)
                continue
            pos = {p: j + 1 for j, p in enumerate(points)}
            if shown:
                ax.boxplot(
                    [values[p] for p in shown], positions=[pos[p] for p in shown], whis=(5, 95), showfliers=False
                )
            # every point labelled by its controller and coordinates, a diverged one too
            few = len(points) <= 12
            ax.set_xticks(
                range(1, len(points) + 1),
                [point_label(p, "\n" if few else ", ") for p in points],
                fontsize=7 if few else 6,
                rotation=0 if few else 90,
            )
            ax.set_xlim(0.5, len(points) + 0.5)
            bad = [p for p in points if rows.at[p, "diverged"] > 0]
            if bad:  # what diverged: a marker at the top of the point's column, with its count
                lo, hi = ax.get_ylim()
                ax.set_ylim(lo, hi + 0.15 * (hi - lo))  # head room: the markers above every box
                top = ax.get_xaxis_transform()
                ax.plot(
                    [pos[p] for p in bad],
                    [0.97] * len(bad),
                    "v",
                    color="C3",
                    ms=7,
                    transform=top,
                    clip_on=False,
                    label="runs diverged (count; no index, not in the box)",
                )
                for p in bad:
                    d, n = int(rows.at[p, "diverged"]), int(rows.at[p, "runs"])
                    ax.annotate(
                        f"{d}/{n}" if d < n else f"all {n}",
                        (pos[p], 0.97),
                        xycoords=top,
                        xytext=(0, -11),
                        textcoords="offset points",
                        ha="center",
                        fontsize=6,
                        color="C3",
                    )
                ax.legend(fontsize=7, loc="lower right")
            ax.set_ylabel(unit_label(key))
        else:
            for c, sc in summary.groupby("controller", sort=False):
                v = ok.loc[ok["controller"] == c, key].dropna().to_numpy()
                d, n = int(sc["diverged"].sum()), int(sc["runs"].sum())
                if v.size:
                    ax.hist(
                        v,
                        bins=60,
                        alpha=0.5,
                        density=True,
                        label=f"{c} ({d} of {n} runs diverged, not shown)" if d else c,
                    )
                elif d:
                    ax.plot([], [], "v", color="C3", label=f"{c}: all {n} runs diverged")
            ax.set_xlabel(unit_label(key))
            u = unit_label(key)[len(key) :].strip(" ()")
            ax.set_ylabel(f"density (1/({u}))" if u and u != "–" else "density")
            ax.legend(fontsize=7)
        shape = "boxes p25..p75, whiskers p5..p95" if len(summary) <= MAX_BOXES else "histogram per controller"
        ax.set_title(f"{key} per run (completed runs; {shape})\n{diverged_note}", fontsize=9)
        save(fig, f"distribution_{key}")
    return written
