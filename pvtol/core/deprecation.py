"""The one way an old spelling is said to be old: a ``DeprecationWarning`` naming the old and the new.

The Python API calls ``deprecated`` where it still takes an old keyword or calling form;
the command line calls it for an old option (pvtol.interface.cli.options), and prints the
warning as one line on stderr (``pvtol: warning: ...``).
"""

from __future__ import annotations

import warnings


class PvtolDeprecationWarning(DeprecationWarning):
    """An old spelling of pvtol's, still taken (shown by default, unlike Python's own DeprecationWarning)."""


warnings.simplefilter("default", PvtolDeprecationWarning)


def deprecated(old: str, new: str, stacklevel: int = 3) -> None:
    """Warn that ``old`` is deprecated and ``new`` is its spelling now."""
    warnings.warn(f"{old} is deprecated; use {new}", PvtolDeprecationWarning, stacklevel=stacklevel)
