"""Sphinx configuration of pvtol's documentation (`make docs`: HTML into docs/_build/html).

The pages are MyST Markdown (myst_parser); the API reference (api.md) is autodoc of the package
root's public names, read from the installed pvtol (`make` installs the checkout editable), with
the numpydoc docstrings rendered by numpydoc. `make docs` runs with -W --keep-going -n: every
warning and every unresolved cross-reference is an error.
"""

from __future__ import annotations

import pvtol

project = "pvtol"
author = "pvtol contributors"
copyright = "pvtol contributors"
try:
    from importlib.metadata import version as _version

    release = _version("pvtol")
except Exception:  # pragma: no cover - not installed: the docs build imports pvtol anyway
    release = ""
version = release

extensions = [
    "myst_parser",
    "numpydoc",
    "sphinx.ext.autodoc",
    "sphinx.ext.mathjax",
]

source_suffix = {".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build"]

# MyST: $...$ and $$...$$ math (generated/EQUATIONS.md, included by equations.md, is written in
# it), ::: fences, and anchors for the headings of every level down to ### so that pages can
# link to sections as page.md#anchor.
myst_enable_extensions = ["dollarmath", "amsmath", "colon_fence"]
myst_heading_anchors = 3

# autodoc: members in the order of the source; the signature without type hints (the
# docstrings' Parameters sections give the types, and a hint such as np.ndarray would be a
# reference that nitpicky mode cannot resolve without intersphinx, which needs the network).
autodoc_member_order = "bysource"
autodoc_typehints = "none"

# numpydoc: the docstrings are rendered, not validated. numpydoc's validation checks
# (numpydoc_validation_checks = {"all"}) flag 68 of the documented names and members, mostly
# for sections this project's terser docstrings leave out: no See Also (SA01, 51 times), no
# Examples (EX01, 50), no extended summary (ES01, 46), then Returns (RT01, 20) and methods'
# parameters (PR01, 15). Passing them would mean rewriting docstrings across the package, so
# they are off; tests/test_docstrings.py checks what the project requires of them (the public
# API's arguments in their Parameters sections).
# Class members are documented by autodoc's :members: in api.md, each with its own docstring;
# numpydoc's member tables are off (they would repeat them as autosummary tables).
numpydoc_validation_checks: set = set()
# numpydoc loads sphinx.ext.autosummary; nothing here uses its generated stub pages
autosummary_generate = False
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
# types in Parameters sections stay text: "dict or sequence", "casadi.Function", "ndarray"
# are descriptions, not Sphinx references (no intersphinx without the network)
numpydoc_xref_param_type = False

html_theme = "alabaster"
html_static_path: list = []
html_title = f"pvtol {release}"
html_theme_options = {"description": "flatness-based ADRC of a PVTOL aircraft with an inverted pendular load"}

# the package is imported here so that a failed import stops the build with its own traceback,
# not with one warning per autodoc directive
assert pvtol.__all__
