"""``python -m pvtol``: the command line (pvtol/interface/cli/)."""

import sys

from .interface.cli import main

sys.exit(main())
