"""The figures and numbers of docs/tuning.md, from the committed gains files beside this script.

    python examples/tuning/figures.py    (after `pvtol tune ...` wrote examples/tuning/*.toml)

The numbers go to figures.json here, the figures to docs/figures/tuning/, where the page shows them.
"""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

import pvtol
from pvtol.interface.figures import write_figures
from pvtol.studies.tuning.tune import grid_abscissa

HERE = Path(__file__).resolve().parent
FIGURES = HERE.parents[1] / "docs" / "figures" / "tuning"
BOX = {"m_p": (0.15, 0.6), "l_p": (0.35, 0.75)}


def main():
    out = {}
    FIGURES.mkdir(parents=True, exist_ok=True)
    # 1. adrc-printed tuned at the nominal plant, beside adrc (printed gains): take-off and landing
    g1 = pvtol.load_gains(HERE / "adrc_printed_nominal.toml", "adrc-printed")
    a = pvtol.analyze("adrc-printed", gains_override=g1)
    out["adrc_printed_tuned_eigenvalues"] = a["eigenvalues"]
    out["adrc_printed_tuned_max_real"] = a["max_real"]
    runs = [pvtol.simulate("adrc", wind_seed=1), pvtol.simulate("adrc-printed", wind_seed=1, gains_override=g1)]
    runs[1].controller = "adrc-printed (tuned)"
    write_figures(runs, FIGURES / "printed_vs_adrc", " (wind seed 1)")
    out["nominal_no_wind"] = {
        "adrc (printed gains)": pvtol.simulate("adrc").metrics,
        "adrc-printed (tuned)": pvtol.simulate("adrc-printed", gains_override=g1).metrics,
    }
    # 2. adrc over the box: spectral abscissa on a 21 x 21 grid before and after
    g2 = pvtol.load_gains(HERE / "adrc_box.toml")
    names, axes, before = grid_abscissa("adrc", BOX, None, 21)
    _, _, after = grid_abscissa("adrc", BOX, g2, 21)
    out["box_grid_worst_max_real"] = {
        "start": float(np.nanmax(before)),
        "tuned": float(np.nanmax(after)),
        "unstable_points_start": int((before >= 0).sum()),
        "unstable_points_tuned": int((after >= 0).sum()),
        "points": before.size,
    }
    out["nominal_no_wind"]["adrc (box-tuned)"] = pvtol.simulate("adrc", gains_override=g2).metrics
    fig, ax = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
    lim = max(abs(np.nanmin([before, after])), abs(np.nanmax([before, after])))
    for axis, grid, title in ((ax[0], before, "adrc, printed gains"), (ax[1], after, "adrc, tuned over the box")):
        m = axis.pcolormesh(axes[0], axes[1], grid.T, cmap="RdBu_r", vmin=-lim, vmax=lim, shading="nearest")
        axis.contour(axes[0], axes[1], grid.T, levels=[-0.2, 0.0], colors=["k", "k"], linestyles=["--", "-"])
        axis.plot(0.3, 0.5, "k*", ms=10)
        axis.set(title=f"{title}: worst max Re {np.nanmax(grid):+.3f}", xlabel=names[0])
    ax[0].set_ylabel(names[1])
    fig.colorbar(m, ax=ax, label="max Re(lambda) at hover (controller at the nominal model)")
    fig.savefig(FIGURES / "adrc_box_map.png", dpi=100)
    (HERE / "figures.json").write_text(json.dumps(out, indent=1) + "\n")
    print(json.dumps({k: v for k, v in out.items() if k != "adrc_printed_tuned_eigenvalues"}, indent=1))


if __name__ == "__main__":
    main()
