"""Gain files: the loop tables of design.toml (alpha_loop, height_loop, flat_loop) as a TOML file.

``pvtol tune`` writes its result in this layout and ``pvtol.load_gains``
reads it back as a ``gains_override`` ({gain name: value}) for simulate,
analyze, montecarlo, margins and map (``--gains FILE`` on the command line).
The layout and the kinds of the keys are design.toml's (pvtol/contract/assumptions.py
DESIGN_SCHEMA); which entry of ``k`` each key feeds is the manifest's
``gain_sources``, written by ``make derive``: each key is the name of the
gain it holds (k_alpha_1, omega_n_y, K_3, ...; ``pvtol.gain_names``). A file
in the old spelling ([alpha_loop] k_1, omega_n; [flat_loop] K = [...]) is
refused with an error naming the old key and its new name.
"""

from __future__ import annotations

import math
import os
import tempfile
import tomllib
from pathlib import Path

from ...contract.assumptions import DESIGN_SCHEMA, renamed_key_error
from ...contract.errors import InputError

#: the tables of design.toml that a gains file holds, every key of each
GAIN_TABLES = ("alpha_loop", "height_loop", "flat_loop")


def _sources(gen, controller):
    info = gen.controller(controller)
    return [
        (name, src)
        for name, src in zip(info["gain_names"], info["gain_sources"])
        if src is not None and src[0] in GAIN_TABLES
    ]


def takes_gains_file(gen, controller) -> bool:
    """Whether ``controller`` has gains in the loop tables of a gains file (the ADRC variants do, smc does not)."""
    return bool(_sources(gen, controller))


def read_tables(path) -> dict:
    """The tables of a gains file, checked against design.toml's layout (ValueError naming the problem)."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise InputError(f"gains file {path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"gains file {path}: cannot be read ({exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"gains file {path}: not valid TOML ({exc})") from None
    for table in data:
        if table not in GAIN_TABLES:
            raise InputError(
                f"gains file {path}: unknown table [{table}]; allowed: " + ", ".join(f"[{t}]" for t in GAIN_TABLES)
            )
    out = {}
    for table in GAIN_TABLES:
        given = data.get(table)
        if not isinstance(given, dict):
            raise InputError(
                f"gains file {path}: table [{table}] is missing (a gains file holds every key of "
                + ", ".join(f"[{t}]" for t in GAIN_TABLES)
                + ")"
            )
        keys = DESIGN_SCHEMA[table]
        for key in given:
            renamed = renamed_key_error(table, key)
            if renamed:
                raise InputError(f"gains file {path}: {renamed}")
            if key not in keys:
                raise InputError(
                    f"gains file {path}: unknown key {key!r} in [{table}]; allowed keys: " + ", ".join(keys)
                )
        out[table] = {}
        for key, kind in keys.items():
            if key not in given:
                raise InputError(f"gains file {path}: key {key!r} missing from [{table}]")
            raw = given[key]
            where = f"[{table}] {key}"
            if kind.startswith("vector:"):
                n = int(kind.split(":")[1])
                if not isinstance(raw, list) or len(raw) != n:
                    raise InputError(f"gains file {path}: {where} = {raw!r}; allowed: a list of {n} numbers")
                out[table][key] = [_number(path, f"{where}[{i}]", v) for i, v in enumerate(raw)]
            else:
                out[table][key] = _number(path, where, raw)
    return out


def _number(path, where, raw) -> float:
    if isinstance(raw, bool) or not isinstance(raw, (int, float)):
        raise InputError(f"gains file {path}: {where} = {raw!r} is not a number")
    if not math.isfinite(raw):
        raise InputError(f"gains file {path}: {where} = {raw!r} is not finite")
    return float(raw)


def load_gains(path, controller: str = "adrc", generated=None) -> dict:
    """A gains file as ``gains_override`` of ``controller``: {gain name: value}.

    Parameters
    ----------
    path : str or Path
        A TOML file with the tables [alpha_loop], [height_loop], [flat_loop]
        of design.toml, every key of each (as ``pvtol tune`` writes it).
    controller : str
        The controller whose gain names to use (an ADRC variant: 'adrc', 'adrc-printed').
    generated : pvtol.Generated, optional
        Another generated/ directory.

    Returns
    -------
    dict
        {gain name: float}; each value is also checked against its rule
        (``gain_rules`` of the manifest: bandwidths and dampings > 0, ...).

    Raises
    ------
    ValueError
        For a missing or unreadable file, invalid TOML, an unknown or missing
        table or key, a value that is not a finite number or breaks its rule,
        or a controller without these tables (the sliding-mode laws).
    """
    from ...core.gains import gain_vector
    from ...core.generated import default_generated
    from ...core.validation import check_generated

    gen = check_generated(generated) or default_generated()
    sources = _sources(gen, controller)
    if not sources:
        raise InputError(
            f"gains file {path}: {controller} has no gains in "
            + ", ".join(f"[{t}]" for t in GAIN_TABLES)
            + "; such files are for the ADRC variants ("
            + ", ".join(c for c in gen.controller_names() if _sources(gen, c))
            + ")"
        )
    tables = read_tables(path)
    out = {}
    for name, src in sources:
        value = tables[src[0]][src[1]]
        out[name] = value[src[2]] if len(src) == 3 else value
    try:
        gain_vector(gen, controller, gen.default_parameters(), out)
    except ValueError as exc:
        raise InputError(f"gains file {path}: {exc}") from None
    return out


def gains_toml(gains: dict, controller: str, gen, header: str = "") -> str:
    """TOML text of the loop tables of ``controller`` with ``gains`` ({gain name: value}, every one of them)."""
    sources = _sources(gen, controller)
    missing = [n for n, _ in sources if n not in gains]
    if missing:
        raise InputError(f"gains: {', '.join(missing)} missing; a gains file holds every loop gain")
    tables: dict = {t: {} for t in GAIN_TABLES}
    for name, src in sources:
        entry = tables[src[0]]
        if len(src) == 3:
            entry.setdefault(src[1], [None] * int(DESIGN_SCHEMA[src[0]][src[1]].split(":")[1]))[src[2]] = gains[name]
        else:
            entry[src[1]] = gains[name]
    lines = [f"# {line}" if line else "#" for line in header.splitlines()]
    for table in GAIN_TABLES:
        lines += ["", f"[{table}]"]
        for key in DESIGN_SCHEMA[table]:
            v = tables[table][key]
            lines.append(
                f"{key} = [{', '.join(repr(float(x)) for x in v)}]" if isinstance(v, list) else f"{key} = {float(v)!r}"
            )
    return "\n".join(lines).lstrip("\n") + "\n"


def write_text_atomic(path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file in the same directory (never half a file)."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent if str(path.parent) else ".", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
