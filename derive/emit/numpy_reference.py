"""Emit the closed loops a second time, as plain numpy code printed by sympy's own NumPyPrinter.

This backend shares nothing with the CasADi printer of emit.py but the
sympy expressions: the numpy reference loop of the runtime (and of the
benchmarks) is an independent check of the CasADi path.
"""

from __future__ import annotations

import sympy as sp
from sympy.printing.numpy import NumPyPrinter

from ..mechanics import symbols as s


class _NamedNumPyPrinter(NumPyPrinter):
    def __init__(self, names):
        super().__init__({"fully_qualified_modules": True})
        self._names = names

    def _print_Symbol(self, expr):
        return self._names.get(expr, str(expr))


def render_module(loops: dict, header: str) -> str:
    """One module with a function ``closed_loop_<name>(x, t, d, p, p_model, k) -> (xdot, y, L)`` per loop.

    Parameters
    ----------
    loops : dict of str to (ClosedLoop, list of parameter symbols, dict of code names)
    """
    out = [
        header,
        '"""The closed loops as plain numpy code (sympy NumPyPrinter): the reference backend.\n\n'
        "Each function takes the same inputs as the casadi.Function of the same name and\n"
        'returns (xdot, y, L) as numpy vectors.\n"""',
        "",
    ]
    bodies = []
    imports = set()
    for fname, (loop, p_syms, names) in loops.items():
        printer = _NamedNumPyPrinter(dict(names))
        exprs = list(loop.xdot) + [loop.outputs[k] for k in loop.outputs] + list(loop.integrands)
        repl, reduced = sp.cse(exprs, symbols=sp.numbered_symbols("_c"), order="canonical")
        for sym, _ in repl:
            printer._names[sym] = str(sym)
        nx, ny = len(loop.xdot), len(loop.outputs)
        body = [f"def {fname}(x, t, d, p, p_model, k):", f'    """{loop.name}: (xdot, y, L) at one point."""']
        for group, syms in (
            ("x", loop.state),
            ("d", list(s.d)),
            ("p", p_syms),
            ("p_model", [s.MODEL_OF[v] for v in p_syms]),
            ("k", loop.k),
        ):
            targets = ", ".join(printer._names.get(v, str(v)) for v in syms)
            body.append(f"    ({targets},) = {group}")
        body += [f"    {sym} = {printer.doprint(val)}" for sym, val in repl]

        def vec(es, printer=printer):
            return "numpy.array([" + ", ".join(printer.doprint(e) for e in es) + "], dtype=float)"

        body.append(f"    xdot = {vec(reduced[:nx])}")
        body.append(f"    y = {vec(reduced[nx : nx + ny])}")
        body.append(f"    L = {vec(reduced[nx + ny :])}")
        body.append("    return xdot, y, L")
        bodies += ["", *body, ""]
        imports |= set(printer.module_imports) | {"numpy"}
    out += [f"import {m}" for m in sorted(imports)] + [""] + bodies
    return "\n".join(out)
