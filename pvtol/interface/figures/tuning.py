"""The figure of a tuning (pvtol.studies.tuning.TuneResult): convergence and held-out indices."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from ...studies.tuning.objective import WEIGHTED


def plot_tuning(result, path) -> Path:
    """Convergence (objective, constraint) and the held-out indices before and after, as one PNG.

    Parameters
    ----------
    result : pvtol.TuneResult
    path : str or Path
        The PNG to write.
    """
    fig, ax = plt.subplots(1, 3, figsize=(14, 4))
    if result.objective:
        ax[0].plot(result.objective, "o-")
    ax[0].set(title="objective (mean weighted indices)", xlabel="iteration (phase 2)", yscale="log")
    n1 = len(result.phase1)
    ax[1].plot(range(-n1, 0), result.phase1, "o-", color="tab:red", label="phase 1")
    ax[1].plot(range(len(result.constraint)), result.constraint, "o-", color="tab:blue", label="phase 2")
    ax[1].axhline(-result.sigma, color="k", ls="--", label=f"-sigma = {-result.sigma:g}")
    ax[1].set(title="worst smooth spectral abscissa", xlabel="iteration", yscale="symlog")
    ax[1].legend()
    keys = [k for k in WEIGHTED if k in result.heldout.get("start", {}).get("indices", {})]
    if keys:
        before = np.array([result.heldout["start"]["indices"][k]["mean"] for k in keys])
        after = np.array([result.heldout["tuned"]["indices"][k]["mean"] for k in keys])
        x = np.arange(len(keys))
        ax[2].bar(x - 0.2, np.nan_to_num(before), 0.4, label="start (none if every run diverged)")
        ax[2].bar(x + 0.2, after, 0.4, label="tuned")
        ax[2].set_xticks(x, keys)
        d0, d1 = result.heldout["start"]["diverged"], result.heldout["tuned"]["diverged"]
        ax[2].set(title=f"held-out means, completed runs (diverged {d0} -> {d1})", yscale="log")
        ax[2].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return Path(path)
