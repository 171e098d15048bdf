"""The figures, one module a study: ``scenario`` (the paper's Figures 5-16), ``maps`` (stability maps),
``margins`` (Bode, Nyquist), ``tuning`` (a tuning's convergence), ``sweeps`` (a sweep's heatmaps). Only this
package draws: the studies compute, and their results' ``plot`` methods hand off to it."""

from .scenario import LABELS, STYLES, applied_input, chattering_figure, chatters, label, plot_run, write_figures

__all__ = ["LABELS", "STYLES", "applied_input", "chattering_figure", "chatters", "label", "plot_run", "write_figures"]
