"""The printer of the Monte Carlo kernels: a CasADi SX instruction list as C on lane vectors.

``LaneCode`` reads the instruction list of one SX function (the monitored RK4 step, the wind map) and
prints each instruction as one C statement on lane vectors of 4 doubles (the vector type ``V`` and the
operations of templates/pvtol_simd.h: GCC/Clang vector extensions, AVX2 on x86-64, plain scalar code
elsewhere), each lane a run. Every work value of the algorithm is classified, by the classes its
arguments have (the caller gives those of the inputs; ``_combine``):

* 'c' invariant: depends on p, k, dt and constants only; computed once per batch;
* 'u' uniform: depends on t as well, equal in every lane; computed once per step;
* 'v' lane: depends on the state or the wind; one vector operation for all lanes;

and, where p, p_model, k are per run (lane inputs), 'l' a lane invariant (of those alone: once per lane
group and run) and 'w' a value of t and the lane invariants, not of the state (lane code once per step,
ahead of the state's, or the per-batch kernel's scalar code when the lanes agree).

Each instruction becomes the same IEEE operation as in CasADi's own C and its virtual machine (no
reassociation, no contraction: compile with -ffp-contract=off; the tables ``_SCALAR`` and ``_VECTOR``), so
the kernels' arithmetic is bit-for-bit that of ``pvtol.simulate``. Only the elementary functions sin,
cos, atan, exp (and log) of lane values can differ: compiled with ``-DPVTOL_FAST_MATH`` on x86-64 with
AVX2 and glibc they are glibc's vector functions (libmvec, within 4 ulp); otherwise each lane calls the
scalar libm function, which is the exact mode. There sin and cos of one lane value are one ``sincos``
call a lane (with glibc), as GCC compiles the sin and cos of one argument in the one-run code
(generated/rk4_<c>.c), a third fewer calls; glibc's sincos returns sin's and cos's bits
(tests/test_c_printer.py checks the lane code against CasADi). Invariant and uniform values, lane
invariants and 'w' values, and every other libm operation, are scalar libm calls in both builds.

A lane statement is printed once; ``interleave`` writes it once per lane group, its variables and
arrays suffixed ``_0``, ``_1``, ... What the kernels' files hold around these statements (the step
functions, the drivers, their templates) is derive/emit/batch_kernels.py's.
"""

from __future__ import annotations

import math

import casadi as ca

from pvtol.contract.kernel_symbols import WIDTH

_OPS = {getattr(ca, a): a[3:] for a in dir(ca) if a.startswith("OP_")}

#: further operations that are one libm call: each lane calls it (exact in both builds, no vector version)
_LIBM_UNARY = {
    "TAN": "tan",
    "ASIN": "asin",
    "ACOS": "acos",
    "SINH": "sinh",
    "COSH": "cosh",
    "TANH": "tanh",
    "ASINH": "asinh",
    "ACOSH": "acosh",
    "ATANH": "atanh",
    "LOG": "log",
    "LOG1P": "log1p",
    "EXPM1": "expm1",
    "ERF": "erf",
    "FLOOR": "floor",
    "CEIL": "ceil",
}
_LIBM_BINARY = {"POW": "pow", "CONSTPOW": "pow", "ATAN2": "atan2", "FMOD": "fmod", "COPYSIGN": "copysign"}
_UNARY = {
    "ASSIGN",
    "NEG",
    "TWICE",
    "SQ",
    "INV",
    "FABS",
    "SIGN",
    "SQRT",
    "NOT",
    "SIN",
    "COS",
    "ATAN",
    "EXP",
    *_LIBM_UNARY,
}

#: scalar C of each operation, as CasADi's code generator writes it
_SCALAR = {
    "ASSIGN": "{0}",
    "ADD": "{0}+{1}",
    "SUB": "{0}-{1}",
    "MUL": "{0}*{1}",
    "DIV": "{0}/{1}",
    "NEG": "-{0}",
    "TWICE": "2.*{0}",
    "SQ": "{0}*{0}",
    "INV": "1./{0}",
    "FABS": "fabs({0})",
    "SQRT": "sqrt({0})",
    "SIGN": "pvtol_sign({0})",
    "LT": "({0}<{1})",
    "LE": "({0}<={1})",
    "EQ": "({0}=={1})",
    "NE": "({0}!={1})",
    "AND": "({0}&&{1})",
    "OR": "({0}||{1})",
    "NOT": "(!{0})",
    "IF_ELSE_ZERO": "({0}?{1}:0)",
    "FMAX": "fmax({0},{1})",
    "FMIN": "fmin({0},{1})",
    "SIN": "sin({0})",
    "COS": "cos({0})",
    "ATAN": "atan({0})",
    "EXP": "exp({0})",
}

#: vector C of each operation (macros and inline functions of templates/pvtol_simd.h)
_VECTOR = {
    "ASSIGN": "{0}",
    "ADD": "{0}+{1}",
    "SUB": "{0}-{1}",
    "MUL": "{0}*{1}",
    "DIV": "{0}/{1}",
    "NEG": "-{0}",
    "TWICE": "{0}+{0}",
    "SQ": "{0}*{0}",
    "INV": "V_ONE/{0}",
    "FABS": "v_fabs({0})",
    "SQRT": "v_sqrt({0})",
    "SIGN": "v_sign({0})",
    "LT": "v_bool({0}<{1})",
    "LE": "v_bool({0}<={1})",
    "EQ": "v_bool({0}=={1})",
    "NE": "v_bool({0}!={1})",
    "AND": "v_bool(({0}!=0)&({1}!=0))",
    "OR": "v_bool(({0}!=0)|({1}!=0))",
    "NOT": "v_bool({0}==0)",
    "IF_ELSE_ZERO": "v_and({0}!=0,{1})",
    "FMAX": "v_fmax({0},{1})",
    "FMIN": "v_fmin({0},{1})",
    "SIN": "v_sin({0})",
    "COS": "v_cos({0})",
    "ATAN": "v_atan({0})",
    "EXP": "v_exp({0})",
}
_SCALAR.update({op: f + "({0})" for op, f in _LIBM_UNARY.items()})
_SCALAR.update({op: f + "({0},{1})" for op, f in _LIBM_BINARY.items()})
_VECTOR.update({op: f"v_lanes({f},{{0}})" for op, f in _LIBM_UNARY.items()})
_VECTOR["LOG"] = "v_log({0})"  # libmvec's in the fast build, libm's per lane otherwise
_VECTOR.update({op: f"v_lanes2({f},{{0}},{{1}})" for op, f in _LIBM_BINARY.items()})

#: as _VECTOR, but sin, cos, atan, exp per lane from scalar libm (in both builds): the lane code of the lane
#: invariants (once per run), which the per-batch kernel computes as scalars
_EXACT_VECTOR = dict(
    _VECTOR,
    SIN="v_lanes(sin,{0})",
    COS="v_lanes(cos,{0})",
    ATAN="v_lanes(atan,{0})",
    EXP="v_lanes(exp,{0})",
    LOG="v_lanes(log,{0})",
)

#: the lane code of values of t and per-run inputs: scalar libm functions, called once if the lanes agree
_UNIFORM_VECTOR = dict(
    _VECTOR,
    SIN="v_same(sin,{0})",
    COS="v_same(cos,{0})",
    ATAN="v_same(atan,{0})",
    EXP="v_same(exp,{0})",
    LOG="v_same(log,{0})",
)


def _sincos_pairs(fn: ca.Function) -> dict:
    """The sin and cos instructions of one work value: each instruction -> its partner's variable number.

    Variables are numbered as LaneCode numbers them (every instruction but
    OUTPUT, from 1); a value is its writing instruction, as work registers
    are reused.
    """
    written, number, seen = {}, {}, {}
    count = 0
    for k in range(fn.n_instructions()):
        op = _OPS[fn.instruction_id(k)]
        if op == "OUTPUT":
            continue
        count += 1
        number[k] = count
        if op in ("SIN", "COS"):
            seen.setdefault(written[fn.instruction_input(k)[0]], {}).setdefault(op, []).append(k)
        written[fn.instruction_output(k)[0]] = k
    pairs = {}
    for ops in seen.values():
        if len(ops.get("SIN", ())) == 1 and len(ops.get("COS", ())) == 1:
            (a,), (b,) = ops["SIN"], ops["COS"]
            pairs[a], pairs[b] = number[b], number[a]
    return pairs


def _combine(classes) -> str:
    """The class of an operation's result from its arguments' classes.

    'c' invariant, 'u' uniform (t), 'v' lane (the state, the wind) as in the
    module docstring; the per-run kernel adds 'l' (a lane invariant: depends
    on per-run inputs p, p_model, k, not on t or the state; one vector per
    lane group for the whole run) and 'w' (lane-valued, from 'u' and 'l', not
    from the state). For 'c', 'u', 'v' alone this is the order c < u < v.
    """
    s = set(classes)
    if "v" in s:
        return "v"
    if "w" in s or {"u", "l"} <= s:
        return "w"
    return "l" if "l" in s else "u" if "u" in s else "c"


def _const(c: float) -> str:
    if math.isnan(c):
        return "NAN"
    if math.isinf(c):
        return "INFINITY" if c > 0 else "-INFINITY"
    return repr(float(c))


class LaneCode:
    """The instruction list of one SX function, classified (the module docstring) and printed as C."""

    def __init__(self, fn: ca.Function, classes: dict, scalar_inputs: dict, lane_inputs: dict, outputs: dict):
        """classes: input index -> 'c' | 'u' | 'l' | 'v' (see _combine), or a sequence of them, one per entry;
        scalar_inputs: index -> C of input nz ``{}``;
        lane_inputs: index -> C array of lane-major input (nz i at [4 i]); outputs: index -> C array."""
        if not fn.is_a("SXFunction"):
            raise TypeError(f"{fn.name()}: only SX functions can be emitted as lane code")
        self.fn = fn
        self.invariant, self.uniform, self.lane = [], [], []
        # per line of self.lane: (lane variables it defines, operation, its arguments' (variable, class), text)
        cls, name = {}, {}
        self.used = set()  # invariants read by the per-step code
        self.lane_invariant = []  # class 'l' (see _combine): computed once per lane group, as vectors
        self.used_lane = set()  # lane invariants read by the per-step code
        self.used_by_lane = set()  # invariants read by the lane invariants
        # class 'w': per step, before the lane code (no state needed), as (variable, its lane code, its scalar
        # code): the scalar one, for a step whose lanes all hold the same lane invariants these read, is the
        # per-batch kernel's uniform code ('u'), each lane invariant read from lane 0 (batch_kernels'
        # _lane_uniform_code)
        self.lane_uniform = []
        self.uniform_lane_inputs = set()  # the lane invariants read by 'w' values
        count = 0
        pair = _sincos_pairs(fn)  # instruction of a sin/cos pair -> the variable number of the other one
        paired = set()  # lane variables a sin/cos pair's first instruction has set
        for k in range(fn.n_instructions()):
            op = _OPS[fn.instruction_id(k)]
            i, o = fn.instruction_input(k), fn.instruction_output(k)
            if op == "OUTPUT":
                w = i[0]
                src = name[w] if cls[w] in "lwv" else f"V_B({name[w]})"
                if cls[w] == "c":
                    self.used.add(name[w])
                elif cls[w] == "l":
                    self.used_lane.add(name[w])
                self.lane.append(f"v_st({outputs[o[0]]} + {WIDTH * o[1]}, {src});")
                continue
            count += 1
            if op == "CONST":
                c, text = "c", _const(fn.instruction_constant(k))
            elif op == "INPUT":
                c = classes[i[0]]
                if not isinstance(c, str):  # one class per entry of the input (the sampled step's d)
                    c = c[i[1]]
                text = scalar_inputs[i[0]].format(i[1]) if c in "cu" else f"v_ld({lane_inputs[i[0]]} + {WIDTH * i[1]})"
            else:
                if op not in _SCALAR:
                    raise NotImplementedError(
                        f"{fn.name()}: operation {op} has no lane code (derive/emit/c_printer.py)"
                    )
                args = [i[0]] if op in _UNARY else list(i[:2])
                c = _combine(cls[a] for a in args)
                if c in "uwv":
                    self.used.update(name[a] for a in args if cls[a] == "c")
                    self.used_lane.update(name[a] for a in args if cls[a] == "l")
                if c == "w":
                    self.uniform_lane_inputs.update(name[a] for a in args if cls[a] == "l")
                    scalar = _SCALAR[op].format(
                        *(
                            _lane0(name[a]) if cls[a] == "l" else scalar_twin(name[a]) if cls[a] == "w" else name[a]
                            for a in args
                        )
                    )
                elif c == "l":
                    self.used_by_lane.update(name[a] for a in args if cls[a] == "c")
                if c in "lwv":  # a lane vector, scalars broadcast; lane invariants with scalar libm functions
                    table = _EXACT_VECTOR if c == "l" else _UNIFORM_VECTOR if c == "w" else _VECTOR
                    text = table[op].format(*(name[a] if cls[a] in "lwv" else f"V_B({name[a]})" for a in args))
                else:
                    text = _SCALAR[op].format(*(name[a] for a in args))
            var = f"{'v' if c == 'w' else c}{count}"
            cls[o[0]], name[o[0]] = c, var
            if var in paired:  # set with its partner (v_sincos below)
                continue
            if c == "v" and k in pair:  # sin and cos of one lane value: one call for both
                partner = f"v{pair[k]}"
                paired.add(partner)
                s_var, c_var = (var, partner) if op == "SIN" else (partner, var)
                self.lane.append(f"V {s_var}, {c_var}; v_sincos({name[i[0]]}, &{s_var}, &{c_var});")
                continue
            if c == "c":
                self.invariant.append((var, text))
            elif c == "l":
                self.lane_invariant.append((var, text))
            elif c == "u":
                self.uniform.append(f"const double {var} = {text};")
            elif c == "w":
                self.lane_uniform.append((var, text, scalar))
            else:
                self.lane.append(f"const V {var} = {text};")

    def invariants_c(self, fname: str, params: str) -> str:
        body = "".join(f"  const double {v} = {t};\n" for v, t in self.invariant)
        body += "".join(f"  c[{j}] = {v};\n" for j, (v, _) in enumerate(self.invariant))
        params = f"{params}, double* restrict c" if params else "double* restrict c"
        return f"static void {fname}({params}) {{\n{body}}}\n"

    def load_invariants(self) -> list:
        return [f"const double {v} = c[{j}];" for j, (v, _) in enumerate(self.invariant) if v in self.used]

    def stored_lane(self) -> list:
        """The lane invariants the per-step code reads, in the order they are stored."""
        return [v for v, _ in self.lane_invariant if v in self.used_lane]

    def lane_invariants_c(self, fname: str, params: str) -> str:
        """C computing the lane invariants of one group of lanes (lane-major inputs) into ``cl``."""
        body = "".join(
            f"  const double {v} = c[{j}];\n" for j, (v, _) in enumerate(self.invariant) if v in self.used_by_lane
        )
        body += "".join(f"  const V {v} = {t};\n" for v, t in self.lane_invariant)
        body += "".join(f"  v_st(cl + {WIDTH * j}, {v});\n" for j, v in enumerate(self.stored_lane()))
        return f"static void {fname}(const double* restrict c, {params}, double* restrict cl) {{\n{body}}}\n"


def _lane0(var: str) -> str:
    """Lane 0 of the first lane group's vector ``var`` (a lane invariant, suffixed _0 as interleave names it)."""
    return f"{var}_0[0]"


def scalar_twin(var: str) -> str:
    """The scalar twin s<n> of the 'w' lane variable v<n> (batch_kernels' _lane_uniform_code)."""
    return f"s{var[1:]}"


def interleave(lines: list, groups: int, pat) -> list:
    """Each lane statement once per lane group, the groups' variables and arrays (what ``pat`` matches, in its
    group 1) suffixed _0, _1, ..."""
    out = []
    for line in lines:
        for g in range(groups):
            out.append(pat.sub(lambda m, g=g: f"{m.group(1)}_{g}", line))
    return out
