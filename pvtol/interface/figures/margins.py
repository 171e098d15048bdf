"""Bode and Nyquist figures of the loop margins at hover (pvtol.studies.margins.MarginsResult)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # before python-control, which imports pyplot
import matplotlib.pyplot as plt

from ...studies.margins import OMEGA, fmt


def plot_margins(result, directory) -> list:
    """Bode and Nyquist plots of every loop as PNG files in ``directory``.

    Parameters
    ----------
    directory : path-like
        Created if missing.

    Returns
    -------
    list of pathlib.Path
        The files written: ``bode_<c>_<point>.png`` and ``nyquist_<c>_<point>.png``.
    """
    import control

    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    tag = result.controller.replace("-", "_")
    written = []
    for r in result.loops:
        plt.figure(figsize=(7, 6))
        control.bode_plot(
            r.L,
            omega=OMEGA,
            dB=True,
            title=f"{result.controller}: {r.loop} loop broken at "
            f"{r.point}; PM {fmt(r.phase_margin)} deg at {fmt(r.gain_crossover)} rad/s",
        )
        path = out / f"bode_{tag}_{r.point}.png"
        plt.gcf().savefig(path, dpi=110)
        plt.close("all")
        written.append(path)
        plt.figure(figsize=(6.5, 6))
        control.nyquist_plot(
            r.L,
            omega=OMEGA,
            warn_encirclements=False,
            title=f"{result.controller}: L at {r.point}; P = {r.open_loop_unstable}, "
            f"N = {r.encirclements} (on Re s = {r.nyquist_shift:.3g})",
        )
        path = out / f"nyquist_{tag}_{r.point}.png"
        plt.gcf().savefig(path, dpi=110)
        plt.close("all")
        written.append(path)
    return written
