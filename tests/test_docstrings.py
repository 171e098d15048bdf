"""Every name of the public API (``pvtol.__all__``) is documented: a docstring, and each argument in its
numpydoc Parameters section (a class: those of its constructor; a dataclass: its fields, in Parameters or
Attributes), as python-control checks."""

import dataclasses
import inspect

import pytest

import pvtol
from pvtol.core import statefbk

PUBLIC = [getattr(pvtol, name) for name in pvtol.__all__] + [statefbk.lqr]


def _section(doc: str, title: str) -> list[str]:
    """The lines of a numpydoc section: after ``title`` and its underline, up to the next section's title."""
    lines = doc.splitlines()
    heads = [i for i in range(len(lines) - 1) if lines[i + 1].strip() and set(lines[i + 1].strip()) == {"-"}]
    for i in heads:
        if lines[i].strip() == title:
            end = next((j for j in heads if j > i), len(lines))
            return lines[i + 2 : end]
    return []


def _documented(doc: str, name: str) -> bool:
    lines = _section(doc, "Parameters") + _section(doc, "Attributes")
    return any(name in line.split(":")[0].replace(" ", "").split(",") for line in lines if not line.startswith(" "))


def _arguments(obj) -> list[str]:
    if dataclasses.is_dataclass(obj):
        return [f.name for f in dataclasses.fields(obj)]
    fn = obj.__init__ if inspect.isclass(obj) else obj
    if fn is object.__init__:
        return []
    return [
        p.name
        for p in inspect.signature(fn).parameters.values()
        if p.name != "self" and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)
    ]


def test_all_lists_the_api():
    assert len(pvtol.__all__) == len(set(pvtol.__all__)) and "simulate" in pvtol.__all__
    for name in pvtol.__all__:
        assert getattr(pvtol, name) is not None
    with pytest.raises(AttributeError, match="no attribute 'not_a_name'"):
        pvtol.not_a_name  # noqa: B018


@pytest.mark.parametrize("obj", PUBLIC, ids=lambda f: f.__name__)
def test_arguments_documented(obj):
    doc = inspect.getdoc(obj) or ""
    assert doc, f"{obj.__name__} has no docstring"
    for name in _arguments(obj):
        assert _documented(doc, name), f"{obj.__name__}: argument {name!r} is not in its Parameters section"
