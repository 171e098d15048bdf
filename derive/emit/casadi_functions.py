"""Emit sympy expressions as readable Python modules that build casadi.Function objects.

The backend is a sympy code printer (``CasadiPrinter``) plus a module
template (``render_function``). Each generated module defines ``build()``,
which creates CasADi SX symbols for the named inputs, evaluates the common
subexpressions one per line in a stable order, and returns a
``casadi.Function`` with named inputs and outputs. No strings are executed:
the generated file is ordinary Python imported like any module.
"""

from __future__ import annotations

import keyword
import textwrap
from dataclasses import dataclass, field

import sympy as sp
from sympy.printing.pycode import PythonCodePrinter


@dataclass
class FunctionSpec:
    """A function to emit.

    Attributes
    ----------
    name : str
        Name of the casadi.Function and of the generated module.
    doc : str
        What it computes, with the paper's equation numbers.
    source : str
        The derive/ module it comes from.
    inputs : list of (str, list of sympy.Symbol, str)
        Input name, its scalar symbols in order, and a description.
    outputs : list of (str, sympy.Matrix, str)
        Output name, its value, and a description.
    """

    name: str
    doc: str
    source: str
    inputs: list
    outputs: list
    code_names: dict = field(default_factory=dict)


class CasadiPrinter(PythonCodePrinter):
    """Print sympy expressions as Python that builds CasADi SX expressions."""

    _ca_functions = {
        "sin": "sin",
        "cos": "cos",
        "tan": "tan",
        "exp": "exp",
        "log": "log",
        "sqrt": "sqrt",
        "atan": "atan",
        "asin": "asin",
        "acos": "acos",
        "atan2": "atan2",
        "Abs": "fabs",
        "sign": "sign",
        "tanh": "tanh",
    }

    def __init__(self, names: dict):
        super().__init__({"fully_qualified_modules": False, "standard": "python3"})
        self._names = names

    def _print_Symbol(self, expr):
        try:
            return self._names[expr]
        except KeyError:
            raise KeyError(f"symbol {expr} has no code name (is it an input?)") from None

    def _print_Function(self, expr):
        name = type(expr).__name__
        if name in self._ca_functions:
            args = ", ".join(self._print(a) for a in expr.args)
            return f"ca.{self._ca_functions[name]}({args})"
        raise TypeError(f"no CasADi translation for function {name}")

    _print_sin = _print_cos = _print_tan = _print_exp = _print_log = _print_Function
    _print_sqrt = _print_atan = _print_asin = _print_acos = _print_Function
    _print_atan2 = _print_Abs = _print_sign = _print_tanh = _print_Function

    def _chain(self, fn: str, expr):
        """An n-ary sympy operation as nested binary CasADi calls."""
        args = [self._print(a) for a in expr.args]
        out = args[0]
        for a in args[1:]:
            out = f"ca.{fn}({out}, {a})"
        return out

    def _print_Max(self, expr):
        return self._chain("fmax", expr)

    def _print_Min(self, expr):
        return self._chain("fmin", expr)

    def _print_Pow(self, expr, rational=False):
        base, e = expr.args
        if e == sp.Rational(1, 2):
            return f"ca.sqrt({self._print(base)})"
        if e == -sp.Rational(1, 2):
            return f"1/ca.sqrt({self._print(base)})"
        if e == -1:
            return f"1/{self.parenthesize(base, sp.printing.precedence.PRECEDENCE['Pow'])}"
        return super()._print_Pow(expr, rational=rational)

    def _print_Piecewise(self, expr):
        *pieces, (last, cond) = expr.args
        if cond != sp.true:
            raise ValueError("Piecewise must end with a (value, True) branch")
        out = self._print(last)
        for value, c in reversed(pieces):
            out = f"ca.if_else({self._print(c)}, {self._print(value)}, {out})"
        return out

    def _print_And(self, expr):
        return self._chain("logic_and", expr)

    def _print_Or(self, expr):
        return self._chain("logic_or", expr)

    def _print_Relational(self, expr):
        op = {"<": "<", "<=": "<=", ">": ">", ">=": ">=", "==": "==", "!=": "!="}[expr.rel_op]
        return f"({self._print(expr.lhs)} {op} {self._print(expr.rhs)})"

    def _print_Pi(self, expr):
        return "ca.pi"

    def _print_Float(self, expr):
        return repr(float(expr))

    def _print_BooleanTrue(self, expr):
        return "1"

    def _print_BooleanFalse(self, expr):
        return "0"


def _code_name(text: str) -> str:
    keep = "".join(c if c.isalnum() else "_" for c in text)
    keep = "_".join(p for p in keep.split("_") if p)
    if not keep or keep[0].isdigit() or keyword.iskeyword(keep):
        keep = "v_" + keep
    return keep


def _matrix_code(printer, M: sp.Matrix) -> str:
    rows, cols = M.shape
    if cols == 1:
        return "ca.vertcat(" + ", ".join(printer.doprint(e) for e in M) + ")"
    body = ",\n        ".join(
        "ca.horzcat(" + ", ".join(printer.doprint(M[i, j]) for j in range(cols)) + ")" for i in range(rows)
    )
    return "ca.vertcat(\n        " + body + ",\n    )"


def render_function(spec: FunctionSpec, header: str) -> str:
    """The text of the generated module for ``spec``."""
    names = dict(spec.code_names)
    used: set = set()
    lines_in = []
    sig_in = []
    in_vars = []
    for in_name, syms, desc in spec.inputs:
        for sym in syms:
            if sym in names:
                nm = names[sym]
            else:
                nm = _code_name(str(sym))
                names[sym] = nm
            if nm in used:
                raise ValueError(f"{spec.name}: two inputs print as {nm}")
            used.add(nm)
        sig_in.append((in_name, len(syms), desc))
        syms_names = [names[sym] for sym in syms]
        if len(syms) == 1 and syms_names[0] == in_name:
            var = in_name
            lines_in.append(f'    {var} = ca.SX.sym("{in_name}")')
        else:
            # the vector keeps its own variable when an entry prints as the input's name
            var = f"_in_{in_name}" if in_name in syms_names else in_name
            lines_in.append(f'    {var} = ca.SX.sym("{in_name}", {len(syms)})')
            lines_in.append("    (")
            lines_in.extend(f"        {nm}," for nm in syms_names)
            lines_in.append(f"    ) = ca.vertsplit({var})")
        in_vars.append(var)

    out_exprs = [sp.Matrix(o) for _, o, _ in spec.outputs]
    flat = [e for M in out_exprs for e in M]
    cse_syms = sp.numbered_symbols("_c")
    repl, reduced = sp.cse(flat, symbols=cse_syms, order="canonical")
    printer = CasadiPrinter(names)
    body = []
    for sym, val in repl:
        names[sym] = str(sym)
        body.append(f"    {sym} = {printer.doprint(val)}")
    k = 0
    out_lines = []
    for (out_name, _, _), M in zip(spec.outputs, out_exprs):
        n = len(M)
        Mr = sp.Matrix(M.shape[0], M.shape[1], reduced[k : k + n])
        k += n
        out_lines.append(f"    {out_name} = ca.SX({_matrix_code(printer, Mr)})")

    in_doc = "\n".join(f"{n} : vector of {m}\n    {d}" for n, m, d in sig_in)
    out_doc = "\n".join(f"{n} : {sp.Matrix(o).shape[0]}x{sp.Matrix(o).shape[1]}\n    {d}" for n, o, d in spec.outputs)
    doc = textwrap.dedent(spec.doc).strip()
    in_names = ", ".join(f'"{n}"' for n, _, _ in spec.inputs)
    out_names = ", ".join(f'"{n}"' for n, _, _ in spec.outputs)
    in_vars = ", ".join(in_vars)
    out_vars = ", ".join(n for n, _, _ in spec.outputs)
    parts = [
        header,
        f'"""{spec.name}: generated from {spec.source}.\n\n{doc}\n\n'
        f"Inputs\n------\n{in_doc}\n\nOutputs\n-------\n{out_doc}\n" + '"""',
        "",
        "import casadi as ca",
        "",
        f'NAME = "{spec.name}"',
        f"INPUTS = ({in_names},)",
        f"OUTPUTS = ({out_names},)",
        f"OPERATION_COUNT = {len(repl)} + {len(flat)}  # intermediate terms + output entries",
        "",
        "",
        "def build() -> ca.Function:",
        f'    """Return the casadi.Function ``{spec.name}``."""',
        "    # inputs",
        *lines_in,
        "    # intermediate terms",
        *body,
        "    # outputs",
        *out_lines,
        f"    return ca.Function(NAME, [{in_vars}], [{out_vars}], list(INPUTS), list(OUTPUTS))",
        "",
    ]
    return "\n".join(parts)
