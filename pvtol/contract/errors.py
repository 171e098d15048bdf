"""The error of bad input: what the user gave (an argument, a file, a flag, a spec) is refused, the message names it.

``InputError`` is a ``ValueError`` (so ``except ValueError`` in user code keeps working); every check of the
project raises it, the generator's as the runtime's. The command line turns it (and only it, with the
mismatch of generated/, an unusable compiler and an unwritable path) into one line on stderr and exit
status 2; any other exception is a bug and keeps its traceback.
"""

from __future__ import annotations


class InputError(ValueError):
    """Bad input, named in the message: which argument, key or value, and what is allowed."""
