"""Every argument of the public API is documented (numpydoc Parameters), as python-control checks."""

import inspect

import pytest

import pvtol
from pvtol import statefbk

PUBLIC = [pvtol.simulate, pvtol.analyze, pvtol.montecarlo, pvtol.load, pvtol.default_gains, pvtol.gain_names,
          statefbk.lqr, pvtol.Generated, pvtol.margins, pvtol.statespace, pvtol.system_names]


@pytest.mark.parametrize("fn", PUBLIC, ids=lambda f: f.__name__)
def test_arguments_documented(fn):
    doc = inspect.getdoc(fn) or ""
    assert doc, f"{fn.__name__} has no docstring"
    params = [p for p in inspect.signature(fn).parameters if p not in ("self",)]
    section = doc.split("Parameters\n----------", 1)
    for name in params:
        documented = len(section) == 2 and any(
            name in line.split(":")[0].replace(" ", "").split(",") for line in section[1].splitlines()
        )
        assert documented, f"{fn.__name__}: argument {name!r} is not in its Parameters section"
