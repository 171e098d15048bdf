"""``python -m pvtol.interface.cli``: the command line, as ``pvtol`` and ``python -m pvtol`` run it."""

import sys

from . import main

sys.exit(main())
