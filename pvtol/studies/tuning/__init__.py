"""Gain tuning by exact gradients through the compiled closed loop (``pvtol tune``).

objective.py: the weighted 30 s indices and their reverse-mode gradient;
stability.py: the hover stability constraint and its gradient; tune.py: the
optimizer and TuneResult; gains_file.py: gains files (design.toml's loop tables).
"""

from .gains_file import load_gains
from .tune import TuneResult, decision_gains, tune

__all__ = ["TuneResult", "decision_gains", "load_gains", "tune"]
