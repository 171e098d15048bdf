"""The C templates of the project, filled strictly: every placeholder given a value, every value used.

The generator's templates (derive/emit/templates/*.in.c, *.in.h: the Monte Carlo kernels' drivers,
numpy's generator, the ziggurat) and the runtime's (pvtol/engines/templates/flight/: the flight code
of ``pvtol export``) are filled by this one mechanism, ``CTemplate``: :class:`string.Template`'s
syntax, ``${name}`` (or ``$name``) a placeholder and ``$$`` a literal ``$``, with a check that names
the template and the placeholders on a missing value, an unused value or a ``$`` that starts no
placeholder. A value is put in as it is, not read for placeholders: a template filled into another
(a driver's loop, a run's set-up) is filled first, then given as a value. A value of whole lines (each
ending in a newline) stands at the start of the line it goes before (``${RUN_SETUP}    for ...``).
"""

from __future__ import annotations

import string


class TemplateError(ValueError):
    """A template that cannot be filled with the values given: which template, which placeholders."""


class CTemplate(string.Template):
    """A C template: ``${name}`` placeholders, ``$$`` a literal ``$``, filled by ``fill``.

    Parameters
    ----------
    text : str
        The template's text.
    name : str
        What the errors call it: the template file's path.

    Examples
    --------
    >>> CTemplate("static int ${TAG}_n = ${N};", "n.in.c").fill(TAG="adrc", N=3)
    'static int adrc_n = 3;'
    """

    def __init__(self, text: str, name: str = "<string>"):
        super().__init__(text)
        self.name = name
        invalid = [m.start() for m in self.pattern.finditer(text) if m.group("invalid") is not None]
        if invalid:
            where = ", ".join(
                f"line {text.count(chr(10), 0, i) + 1}, column {i - text.rfind(chr(10), 0, i)}" for i in invalid
            )
            raise TemplateError(f"{name}: a '$' that starts no placeholder at {where} (a literal '$' is '$$')")
        #: the placeholders, in the order they first appear
        self.placeholders = tuple(self.get_identifiers())

    @classmethod
    def read(cls, path) -> CTemplate:
        """The template of the file ``path`` (a :class:`pathlib.Path` or an :mod:`importlib.resources` file)."""
        return cls(path.read_text(), str(path))

    def fill(self, **values) -> str:
        """The text with each placeholder replaced by its value (``str`` of it).

        Raises
        ------
        TemplateError
            If a placeholder has no value, or a value no placeholder; the message names the template and them.
        """
        missing = [p for p in self.placeholders if p not in values]
        unused = sorted(set(values) - set(self.placeholders))
        if missing or unused:
            problems = ([f"no value for the placeholder(s) {', '.join(missing)}"] if missing else []) + (
                [f"no placeholder for the value(s) {', '.join(unused)}"] if unused else []
            )
            raise TemplateError(f"{self.name}: " + "; ".join(problems))
        return self.substitute(values)
