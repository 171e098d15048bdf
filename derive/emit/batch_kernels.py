"""The Monte Carlo kernels: many runs of the monitored RK4 step at once, in SIMD lanes, as C files.

CasADi's code generator writes one run at a time (generated/rk4_<c>.c). For
Monte Carlo batches this module emits generated/batch_<c>.c: the monitored
RK4 step (pvtol/contract/rk4.py) and the wind map (derive/control/crosswind.py),
their CasADi SX algorithms printed instruction by instruction as C on lane
vectors of 4 doubles (derive/emit/c_printer.py), two lane groups interleaved,
so 8 runs advance together, and the drivers around them, filled from the
templates beside this module. Every work value of the algorithm is in one of
the printer's classes:

* invariant: depends on p, k, dt and constants only; computed once per batch;
* uniform: depends on t as well, equal in every lane; computed once per step;
* lane: depends on the state or the wind; one vector operation for all lanes.

Each instruction is the same IEEE operation as in CasADi's own C, so the
kernel's arithmetic is bit-for-bit that of ``pvtol.simulate`` but for the
elementary functions of lane values in the fast build (libmvec; the printer's
docstring says which).

Each file has two drivers over the same instruction list:
``pvtol_batch_<c>`` takes p, p_model, k and the initial accumulator once for
the whole batch (the classes above), ``pvtol_batch_lanes_<c>`` takes them per
run (lane inputs). In the per-run kernel a value of p, p_model, k (and dt)
alone is a lane invariant, computed once per group of 4 runs with scalar libm
functions (what the per-batch kernel computes once per batch); a value of t
and of those is lane code once per step, ahead of the state's lane code
(what the per-batch kernel computes once per step as a scalar). Elementary
functions of both kinds are scalar libm, in both builds (those of the second
kind, the reference trajectory's exp, called once for 4 lanes that hold the
same argument), so with equal rows the per-run kernel gives the per-batch
kernel's bits in either build, and which of the two ran a run does not
change its result. When the 8 runs of a call hold the same lane invariants
that the values of the second kind read (equal gains, the plants apart or
not), the step computes those values once, as the per-batch kernel's scalar
code, and broadcasts them (``lanes_agree_<c>``): the same operations on the
same numbers, without a vector operation per lane group.

Each kernel has two drivers: ``pvtol_batch_<tag>`` takes every run's uniform
numbers; ``pvtol_batch_seeded_<tag>`` draws them itself, one generator per
lane, with a C translation of numpy's SeedSequence, PCG64 and
``Generator.random`` (``_RNG``: integer arithmetic, so bit for bit numpy's
numbers on every machine), so that no uniform numbers are made in Python or
cross into the kernel. generated/wind.c has the same generator for the wind
of ``pvtol.simulate`` (from a SeedSequence's pool), and the wind map with
the same operations on each value, laid out for one run: its values in row
order, LANES of them mapped as they lie by the code of one component
(``_wind_one``), the scales read as lane vectors.

The sampled-data loop (pvtol/contract/sampled.py) has its own kernel,
generated/batch_<c>_sampled.c (``render_sampled``): the per-run kernel of its
monitored step (k: the gains, then the implementation's numbers q, per lane),
whose d has the wind, the measurement noise and the schedule rows; the
schedule (one value for every lane) is made by the driver from the step
index, N = T_s/dt and the delay in steps, and read as uniform scalars (an
input can have one class per entry). The driver draws the wind as above and
each run's noise from its own stream (SeedSequence(S, spawn_key=(run,
NOISE_STREAM))): standard normal numbers by the ziggurat of
generated/pvtol_ziggurat.h (derive/control/sensor_noise.py; integer and IEEE
arithmetic, libm's exp and log on its rare slow path, so bit for bit the
runtime's reference in every build), a block of samples at a time.
"""

from __future__ import annotations

import re
from pathlib import Path

import casadi as ca

from pvtol.contract.kernel_symbols import (
    GROUPS,
    LANES,
    WIDTH,
)
from pvtol.contract.templates import CTemplate

from .c_printer import LaneCode, interleave, scalar_twin

#: PCG64's multiplier (numpy's PCG_DEFAULT_MULTIPLIER_128), and what four steps of the generator multiply and add
#: (RNG_MULT4, RNG_SUM4 of _RNG, for rng_fill)
PCG_MULT = (2549297995355413924 << 64) | 4865540595714422341
PCG_MULT4 = pow(PCG_MULT, 4, 2**128)
PCG_SUM4 = (1 + PCG_MULT + pow(PCG_MULT, 2, 2**128) + pow(PCG_MULT, 3, 2**128)) % 2**128

#: the hand-written C: real .h/.c files beside this module; the *.in.c, *.in.h are templates (CTemplate: ${NAME}
#: placeholders) filled here, the others included as they are
TEMPLATES = Path(__file__).resolve().parent / "templates"


def _template(name: str) -> CTemplate:
    """The template ``templates/<name>``."""
    return CTemplate.read(TEMPLATES / name)


_PRELUDE = (TEMPLATES / "pvtol_simd.h").read_text()
_RNG = _template("pvtol_rng.in.h").fill(
    MULT_HI=f"{PCG_MULT >> 64}ULL",
    MULT_LO=f"{PCG_MULT % 2**64}ULL",
    MULT4_HI=f"{PCG_MULT4 >> 64}ULL",
    MULT4_LO=f"{PCG_MULT4 % 2**64}ULL",
    SUM4_HI=f"{PCG_SUM4 >> 64}ULL",
    SUM4_LO=f"{PCG_SUM4 % 2**64}ULL",
)

#: the headers of the kernels and of wind.c, written once into generated/ beside them: name -> (template, text)
HEADERS = {"pvtol_simd.h": ("pvtol_simd.h", _PRELUDE), "pvtol_rng.h": ("pvtol_rng.in.h", _RNG)}
_INCLUDES = "".join(f'#include "{name}"\n' for name in HEADERS)
#: the header of the measurement noise's ziggurat (``render_ziggurat``), included by the sampled kernels and wind.c
ZIGGURAT_HEADER = "pvtol_ziggurat.h"
ZIGGURAT_TEMPLATE = "pvtol_ziggurat.in.h"


def render_ziggurat(tables_c: str) -> str:
    """generated/pvtol_ziggurat.h: the ziggurat's C (its template) with ``tables_c``, the definitions of its tables
    (derive/control/sensor_noise.py ``render_c_tables``)."""
    return _template(ZIGGURAT_TEMPLATE).fill(ZIG_TABLES=tables_c)


#: the per-batch kernel's and the wind's lane variables and arrays, suffixed per lane group (interleave)
_GROUPED = re.compile(r"\b(v\d+|acc|nxt|d|u)\b")


def render(tag: str, monitored: ca.Function, wind: ca.Function, header: str) -> str:
    """C source of the Monte Carlo kernel of controller ``tag``."""
    n_acc = monitored.size1_in("acc")
    n_d = monitored.size1_in("d")
    if wind.size1_out(0) != n_d:
        raise ValueError(f"wind map gives {wind.size1_out(0)} values, the step takes {n_d}")
    names = monitored.name_in()
    pos = {n: names.index(n) for n in ("acc", "t", "d", "p", "p_model", "k", "dt")}
    step = LaneCode(
        monitored,
        {
            pos["acc"]: "v",
            pos["d"]: "v",
            pos["t"]: "u",
            pos["p"]: "c",
            pos["p_model"]: "c",
            pos["k"]: "c",
            pos["dt"]: "c",
        },
        {pos["t"]: "t", pos["p"]: "p[{}]", pos["p_model"]: "pm[{}]", pos["k"]: "k[{}]", pos["dt"]: "dt"},
        {pos["acc"]: "acc", pos["d"]: "d"},
        {0: "nxt"},
    )
    wmap = _wind_kernel(wind)
    n_cs, n_cw = max(len(step.invariant), 1), max(len(wmap.invariant), 1)
    lanes = ", ".join(
        f"const double* restrict acc_{g}, const double* restrict d_{g}, double* restrict nxt_{g}" for g in range(GROUPS)
    )
    ind = "\n  ".join
    driver, seeded = _drivers(tag, n_cs, n_cw)
    src = [
        header,
        f"/* Monte Carlo kernel of {tag}: {monitored.name()} and {wind.name()}, {LANES} runs at a time\n"
        f"   ({GROUPS} groups of {WIDTH} lanes). Emitted from their CasADi instruction lists by\n"
        "   derive/emit/batch_kernels.py; see there for what each value class means. */\n",
        _INCLUDES,
        f"#define NACC {n_acc}\n#define ND {n_d}\n#define LANES {LANES}\n",
        step.invariants_c(
            f"step_invariants_{tag}",
            "const double* restrict p, const double* restrict pm, const double* restrict k, double dt",
        ),
        f"/* one monitored RK4 step of {LANES} runs; arrays lane-major: value i of lane l at [4 i + l] */\n"
        f"static inline void step_{tag}(const double* restrict c, double t, {lanes}) {{\n  "
        + ind(step.load_invariants() + step.uniform + interleave(step.lane, GROUPS, _GROUPED))
        + "\n}\n",
        _wind_c(wmap, tag),
        driver,
        _render_lanes(tag, monitored, n_cw),
        seeded,
    ]
    return "\n".join(src)


#: the per-run kernel's lane variables and arrays, suffixed per lane group
_GROUPED_LANES = re.compile(r"\b(v\d+|l\d+|acc|nxt|d|cl)\b")


def _grouped_step(step) -> tuple:
    """(parameters, call arguments, body, n_cl) of a step over GROUPS groups of WIDTH lanes: each group its
    accumulators, wind, next accumulators and stored lane invariants (``cl``)."""
    lanes = ", ".join(
        f"const double* restrict acc_{g}, const double* restrict d_{g}, double* restrict nxt_{g}, "
        f"const double* restrict cl_{g}"
        for g in range(GROUPS)
    )
    n_cl = max(len(step.stored_lane()), 1)
    step_args = ", ".join(
        f"acc[cur] + {WIDTH * g} * NACC, dd + {WIDTH * g} * ND, acc[1 - cur] + {WIDTH * g} * NACC, "
        f"cl + {WIDTH * g} * {n_cl}"
        for g in range(GROUPS)
    )
    body = step.load_invariants() + _lane_invariants_at_use(
        step.uniform + _lane_uniform_code(step) + interleave(step.lane, GROUPS, _GROUPED_LANES), step.stored_lane()
    )
    return lanes, step_args, body, n_cl


def _render_lanes(tag: str, monitored: ca.Function, n_cw: int) -> str:
    """C of ``pvtol_batch_lanes_<tag>``: the kernel with p, p_model, k and the initial accumulator per run.

    The same instruction list as the per-batch kernel, classified with p,
    p_model, k as lane inputs: what depends on them alone is computed once per
    lane group and run ('l'), what the per-batch kernel computes once per step
    as a scalar ('u' with p) is lane code with scalar libm functions ('w'), so
    with equal rows the result is the per-batch kernel's bit for bit in either
    build. Reuses the wind code of the per-batch kernel (same file).
    """
    names = monitored.name_in()
    pos = {n: names.index(n) for n in ("acc", "t", "d", "p", "p_model", "k", "dt")}
    n_acc, n_p, n_k = (monitored.size1_in(n) for n in ("acc", "p", "k"))
    if monitored.size1_in("p_model") != n_p:
        raise ValueError(f"p_model has {monitored.size1_in('p_model')} values, p {n_p}")
    step = LaneCode(
        monitored,
        {
            pos["acc"]: "v",
            pos["d"]: "v",
            pos["t"]: "u",
            pos["p"]: "l",
            pos["p_model"]: "l",
            pos["k"]: "l",
            pos["dt"]: "c",
        },
        {pos["t"]: "t", pos["dt"]: "dt"},
        {pos["acc"]: "acc", pos["d"]: "d", pos["p"]: "p", pos["p_model"]: "pm", pos["k"]: "k"},
        {0: "nxt"},
    )
    lanes, step_args, body, n_cl = _grouped_step(step)
    text = [
        f"/* The per-run kernel of {tag}: p, p_model, k per run (lane inputs); dt, t as above. */\n",
        _SAME,
        step.invariants_c(f"step_invariants_lanes_{tag}", "double dt"),
        f"/* the lane invariants (functions of p, p_model, k, dt) of one group of {WIDTH} runs */\n",
        step.lane_invariants_c(
            f"step_lane_invariants_{tag}",
            "const double* restrict p, const double* restrict pm, const double* restrict k",
        ),
        _lanes_agree_c(tag, step),
        f"/* one monitored RK4 step of {LANES} runs, each with its own lane invariants cl; same: lanes_agree_{tag} */\n"
        f"static inline void step_lanes_{tag}(const double* restrict c, int same, double t, {lanes}) {{\n  "
        + "\n  ".join(body)
        + "\n}\n",
        _lanes_drivers(tag, step_args, max(len(step.invariant), 1), n_cw, n_cl, n_p, n_k),
    ]
    return "\n".join(text)


def _lane_invariants_at_use(lines: list, stored: list) -> list:
    """The per-run step's ``lines`` with each lane invariant read from ``cl`` where it is used, not loaded into a
    variable at the top: ``l<n>_<g>`` becomes ``v_ld(cl_<g> + offset)``, and lane 0 of group 0, ``l<n>_0[0]``,
    ``cl_0[offset]``.

    The same values, so the same bits. Loaded at the top, the hundred lane invariants of each group live
    through the whole step, more than the registers hold, and are spilled to the stack and read back; read
    at the use, each load folds into its operation. Measured on one thread (128 runs a call, the median of
    nine alternating calls of each): the per-run kernel with equal rows at 0.92-0.93x the per-batch kernel's
    runs/s with the loads at the top, 1.01x with them at the uses.
    """
    offset = {v: WIDTH * j for j, v in enumerate(stored)}

    def read(m):
        v, g, lane0 = m.groups()
        if v not in offset:
            return m.group(0)
        return f"cl_{g}[{offset[v]}]" if lane0 else f"v_ld(cl_{g} + {offset[v]})"

    return [_LANE_INVARIANT.sub(read, line) for line in lines]


_LANE_INVARIANT = re.compile(r"\b(l\d+)_(\d+)\b(\[0\])?")


def _lane_uniform_code(step: LaneCode) -> list:
    """The per-run step's 'w' values (of t and the lane invariants: the reference trajectory): as scalars if ``same``.

    When every lane holds the same lane invariants that these values read (runs
    with equal gains, say), each value is equal in every lane, and the step
    computes it once, with the per-batch kernel's scalar code, then broadcasts
    it: the same operations on the same numbers as in every lane, hence the
    same bits, without the vector arithmetic of every lane group and with one
    libm call for all lanes (``v_same`` calls one a group). Otherwise the lane
    code, each group's values apart.
    """
    if not step.lane_uniform:
        return ["(void)same;"]
    declared = [f"V {', '.join(f'{v}_{g}' for g in range(GROUPS))};" for v, _, _ in step.lane_uniform]
    scalar = [f"const double {scalar_twin(v)} = {text};" for v, _, text in step.lane_uniform]
    broadcast = [
        " = ".join(f"{v}_{g}" for g in range(GROUPS)) + f" = V_B({scalar_twin(v)});" for v, _, _ in step.lane_uniform
    ]
    lanes = interleave([f"{v} = {text};" for v, text, _ in step.lane_uniform], GROUPS, _GROUPED_LANES)
    return (
        declared
        + ["if (same) { /* every lane holds the same lane invariants these read */"]
        + [f"  {line}" for line in scalar + broadcast]
        + ["} else {"]
        + [f"  {line}" for line in lanes]
        + ["}"]
    )


def _lanes_agree_c(tag: str, step: LaneCode) -> str:
    """C of ``lanes_agree_<tag>(cl)``: 1 if the lane groups' invariants ``cl`` that the 'w' values read hold the same
    bits in every lane of every group (then the step computes those values as scalars: _lane_uniform_code)."""
    stored = step.stored_lane()
    idx = sorted(stored.index(v) for v in step.uniform_lane_inputs)
    n_cl = max(len(stored), 1)  # the lane invariants of a group in cl
    head = (
        f"/* 1 if every lane of the {GROUPS} groups' lane invariants cl holds the same bits of each one the\n"
        f"   reference's lane code reads (runs with equal gains): the step then computes it once, as scalars */\n"
        f"static int lanes_agree_{tag}(const double* restrict cl) {{\n"
    )
    if not idx:
        return head + "  (void)cl;\n  return 1;\n}\n"
    return head + (
        f"  static const int idx[] = {{{', '.join(map(str, idx))}}};\n"
        f"  for (unsigned i = 0; i < sizeof idx / sizeof idx[0]; ++i)\n"
        f"    for (int g = 0; g < {GROUPS}; ++g)\n"
        f"      for (int l = 0; l < {WIDTH}; ++l)\n"
        f"        if (memcmp(cl + g * {WIDTH} * {n_cl} + {WIDTH} * idx[i] + l, "
        f"cl + {WIDTH} * idx[i], sizeof(double)))\n"
        f"          return 0;\n"
        f"  return 1;\n}}\n"
    )


_SAME = _template("v_same.in.c").fill()

#: the pieces of the drivers, per batch (_BATCH_LOOP) and per run (_LANES_LOOP): the runs of a group of LANES
#: (the last run padding the group), each lane's generator of the batch's run, and the wind sample from the uniform
#: numbers passed in or from the lane's generator
_RUNS_PADDED = _template("runs_padded.in.c").fill()
_RUNS_SEEDED = _template("runs_seeded.in.c").fill()
_RUNS_SEEDED_LANES = _template("runs_seeded_lanes.in.c").fill(RUNS_PADDED=_RUNS_PADDED)
_WIND_FROM_U = _template("wind_from_u.in.c")
_WIND_DRAWN = _template("wind_drawn.in.c")
_BATCH_LOOP = _template("batch_loop.in.c")
_LANES_LOOP = _template("lanes_loop.in.c")
#: the heads of the drivers (their signatures and invariants) and the seeded kernel's generator alone
_BATCH_HEAD = _template("batch_head.in.c")
_BATCH_SEEDED_HEAD = _template("batch_seeded_head.in.c")
_UNIFORMS_C = _template("uniforms.in.c")
_LANES_HEAD = _template("batch_lanes_head.in.c")
_LANES_SEEDED_HEAD = _template("batch_lanes_seeded_head.in.c")

_WIND_ARGS = ", ".join(f"uu + {WIDTH * g} * ND, dd + {WIDTH * g} * ND" for g in range(GROUPS))
_STEP_ARGS = ", ".join(
    f"acc[cur] + {WIDTH * g} * NACC, dd + {WIDTH * g} * ND, acc[1 - cur] + {WIDTH * g} * NACC" for g in range(GROUPS)
)


def _drivers(tag: str, n_cs: int, n_cw: int) -> tuple:
    """C of the per-batch drivers: ``pvtol_batch_<tag>`` (the wind's uniform numbers passed in) and
    ``pvtol_batch_seeded_<tag>`` (drawn by a generator per lane) with ``pvtol_uniforms_<tag>``; one loop
    (_BATCH_LOOP), the two differing where the numbers come from."""

    def loop(run_setup, wind_sample):
        return _BATCH_LOOP.fill(
            TAG=tag,
            STEP_ARGS=_STEP_ARGS,
            RUN_SETUP=run_setup,
            WIND_SAMPLE=wind_sample.fill(TAG=tag, WIND_ARGS=_WIND_ARGS),
        )

    return (
        _BATCH_HEAD.fill(TAG=tag, N_CS=n_cs, N_CW=n_cw) + loop(_RUNS_PADDED, _WIND_FROM_U) + "\n",
        _BATCH_SEEDED_HEAD.fill(TAG=tag, N_CS=n_cs, N_CW=n_cw)
        + loop(_RUNS_SEEDED, _WIND_DRAWN)
        + _UNIFORMS_C.fill(TAG=tag),
    )


def _lanes_drivers(tag: str, step_args: str, n_cs: int, n_cw: int, n_cl: int, n_p: int, n_k: int) -> str:
    """C of the per-run drivers: the wind's uniform numbers passed in (``pvtol_batch_lanes_<tag>``) or drawn by a
    generator per lane (``pvtol_batch_lanes_seeded_<tag>``); one loop (_LANES_LOOP), the two differing where the
    numbers come from."""

    def loop(run_setup, wind_sample):
        return _LANES_LOOP.fill(
            TAG=tag,
            STEP_ARGS=step_args,
            N_CL=n_cl,
            N_P=n_p,
            N_K=n_k,
            RUN_SETUP=run_setup,
            WIND_SAMPLE=wind_sample.fill(TAG=tag, WIND_ARGS=_WIND_ARGS),
        )

    return (
        _LANES_HEAD.fill(TAG=tag, N_CS=n_cs, N_CW=n_cw, N_P=n_p, N_K=n_k)
        + loop(_RUNS_PADDED, _WIND_FROM_U)
        + _LANES_SEEDED_HEAD.fill(TAG=tag, N_CS=n_cs, N_CW=n_cw)
        + loop(_RUNS_SEEDED_LANES, _WIND_DRAWN)
    )


_WIND_DRIVER = _template("wind_driver.in.c")


def _wind_kernel(wind: ca.Function) -> LaneCode:
    names = wind.name_in()
    return LaneCode(
        wind,
        {names.index("u"): "v", names.index("scale"): "c"},
        {names.index("scale"): "scale[{}]"},
        {names.index("u"): "u"},
        {0: "d"},
    )


def _wind_c(wmap: LaneCode, suffix: str) -> str:
    wl = ", ".join(f"const double* restrict u_{g}, double* restrict d_{g}" for g in range(GROUPS))
    return (
        wmap.invariants_c(f"wind_invariants_{suffix}", "const double* restrict scale")
        + f"/* the wind of {LANES} runs from their uniform numbers */\n"
        f"static inline void wind_{suffix}(const double* restrict c, {wl}) {{\n  "
        + "\n  ".join(wmap.load_invariants() + interleave(wmap.lane, GROUPS, _GROUPED))
        + "\n}\n"
    )


def _wind_one(wind: ca.Function) -> ca.Function:
    """One component of ``wind``: ``wind_one(u, s) -> d``, d = s w(u), the operations of each component of wind."""
    n = wind.size1_out(0)
    if wind.name_in() != ["u", "scale"] or wind.size1_in(0) != n or wind.size1_in(1) != n:
        raise ValueError(f"{wind.name()}: expected (u, scale) -> d of {n} components each")
    u, s = ca.SX.sym("u"), ca.SX.sym("s")
    d = wind(ca.repmat(u, n, 1), ca.repmat(s, n, 1))
    one = ca.Function("wind_one", [u, s], [d[0]], ["u", "s"], ["d"])
    for i in range(1, n):  # every component is the same function of (u_i, scale_i): one code serves them all
        if not ca.is_equal(d[i], d[0], 1000):
            raise ValueError(f"{wind.name()}: component {i} is not component 0's function of (u_{i}, scale_{i})")
    return one


def _wind_flat_c(wind: ca.Function) -> tuple:
    """C of ``wind_flat``: the lane code of one component on two vectors of values of any components (their
    scales as lane vectors), and of its constants; and the number of these."""
    flat = LaneCode(_wind_one(wind), {0: "v", 1: "v"}, {}, {0: "u", 1: "s"}, {0: "d"})
    wl = ", ".join(
        f"const double* restrict u_{g}, const double* restrict s_{g}, double* restrict d_{g}" for g in range(GROUPS)
    )
    return (
        flat.invariants_c("wind_invariants_flat", "")
        + f"/* the wind of {LANES} values of any components from their uniform numbers and scales */\n"
        f"static inline void wind_flat(const double* restrict c, {wl}) {{\n  "
        + "\n  ".join(flat.load_invariants() + interleave(flat.lane, GROUPS, _GROUPED_FLAT))
        + "\n}\n",
        max(len(flat.invariant), 1),
    )


_GROUPED_FLAT = re.compile(r"\b(v\d+|d|u|s)\b")

#: values of the uniform numbers mapped at a time in pvtol_wind_pool (a multiple of the scale period)
WIND_BLOCK = 960


def render_wind(wind: ca.Function, header: str) -> str:
    """C source of the wind map alone, ``pvtol_wind_map(n, u, scale, d)``: the operations of the kernels' wind.

    The kernels map the ND components of LANES runs (lane-major); here the values of one run are in row
    order, so each LANES of them are mapped as they lie, by one component's code with the scales as lane
    vectors: the same operations on each value, in the same order, without transposes.
    """
    n_d = wind.size1_out(0)
    period = LANES * n_d  # a multiple of LANES and of ND: the scale pattern of every block of LANES values repeats
    if WIND_BLOCK % period:
        raise ValueError(f"WIND_BLOCK = {WIND_BLOCK} is not a multiple of the scale period {period}")
    flat_c, n_cf = _wind_flat_c(wind)
    args = ", ".join(f"u + j + {WIDTH * g}, s + {WIDTH * g}, d + j + {WIDTH * g}" for g in range(GROUPS))
    pad = ", ".join(f"uu + {WIDTH * g}, s + {WIDTH * g}, dd + {WIDTH * g}" for g in range(GROUPS))
    return "\n".join(
        [
            header,
            f"/* {wind.name()} over many samples, {LANES} values at a time, with the operations of the Monte Carlo\n"
            "   kernels' wind (generated/batch_<controller>.c). Emitted by derive/emit/batch_kernels.py. */\n",
            _INCLUDES + f'#include "{ZIGGURAT_HEADER}"\n',
            f"#define ND {n_d}\n#define LANES {LANES}\n#define SP_PERIOD {period}\n#define WIND_BLOCK {WIND_BLOCK}\n",
            flat_c,
            _WIND_DRIVER.fill(N_CF=n_cf, WIND_FLAT_ARGS=args, WIND_PAD_ARGS=pad),
        ]
    )


# -- the sampled-data loop --------------------------------------------------------------------------
#: the rows of the sampled step's d that are its schedule (the same in every lane, read as scalars)
SCHEDULE_ROWS = ("sample", "switch_before", "switch_after", "first")
#: uint32 words of the noise stream's further spawn-key entries the driver takes at most
STREAM_MAX = 6
#: samples whose noise the driver draws at a time (each lane's normals by zig_normals)
NOISE_BLOCK = 32
_SAMPLED_DRIVER = _template("batch_sampled.in.c")


def render_sampled(tag: str, monitored: ca.Function, wind: ca.Function, n_noise: int, header: str, d_rows) -> str:
    """C source of the Monte Carlo kernel of the sampled-data loop of controller ``tag``: ``pvtol_batch_sampled_<tag>``.

    ``monitored`` is the sampled loop's monitored step (pvtol/contract/sampled.py), ``d_rows`` the names of
    the rows of its d (``sampled.D_ROWS``): the wind (``wind``'s outputs, first), the ``n_noise`` noise rows,
    and the schedule (SCHEDULE_ROWS). The step is translated as for the per-run kernel (``_render_lanes``:
    p, p_model and k, the gains followed by q, per lane), with the schedule rows of d as uniform values
    (class 'u', one scalar per step, computed by the driver from the step index), the wind and noise rows as
    lane values. The noise is the ziggurat's (generated/pvtol_ziggurat.h), drawn per lane, the same bits in
    both builds; the fast build takes the sin, cos, atan, exp of the step's lane values from libmvec, as in
    the continuous loop's kernel.
    """
    d_rows = list(d_rows)
    n_d, n_w, n_n = len(d_rows), wind.size1_out(0), int(n_noise)
    if monitored.size1_in("d") != n_d:
        raise ValueError(f"{monitored.name()} takes d of {monitored.size1_in('d')} rows, d_rows names {n_d}")
    missing = [r for r in SCHEDULE_ROWS if r not in d_rows]
    if missing:
        raise ValueError(f"d_rows {d_rows} lacks the schedule rows {missing}")
    row_noise = n_w  # the noise rows follow the wind's
    if any(d_rows.index(r) < n_w + n_n for r in SCHEDULE_ROWS):
        raise ValueError(f"d_rows {d_rows}: expected the {n_w} wind rows, then the {n_n} noise rows, then the schedule")
    names = monitored.name_in()
    pos = {n: names.index(n) for n in ("acc", "t", "d", "p", "p_model", "k", "dt")}
    n_acc, n_p, n_k = (monitored.size1_in(n) for n in ("acc", "p", "k"))
    if monitored.size1_in("p_model") != n_p:
        raise ValueError(f"p_model has {monitored.size1_in('p_model')} values, p {n_p}")
    schedule = {d_rows.index(r) for r in SCHEDULE_ROWS}
    step = LaneCode(
        monitored,
        {
            pos["acc"]: "v",
            pos["d"]: tuple("u" if i in schedule else "v" for i in range(n_d)),
            pos["t"]: "u",
            pos["p"]: "l",
            pos["p_model"]: "l",
            pos["k"]: "l",
            pos["dt"]: "c",
        },
        {pos["t"]: "t", pos["dt"]: "dt", pos["d"]: "fl[{}]"},
        {pos["acc"]: "acc", pos["d"]: "d", pos["p"]: "p", pos["p_model"]: "pm", pos["k"]: "k"},
        {0: "nxt"},
    )
    wmap = _wind_kernel(wind)
    ts = f"{tag}_sampled"
    lanes, step_args, body, n_cl = _grouped_step(step)
    wind_args = ", ".join(f"uw + {WIDTH * g} * NW, dd + {WIDTH * g} * ND" for g in range(GROUPS))
    rows = "".join(f"#define ROW_{r.upper()} {d_rows.index(r)}\n" for r in SCHEDULE_ROWS)
    driver = _SAMPLED_DRIVER.fill(
        RUNS_PADDED=_RUNS_PADDED,
        STEP_ARGS=step_args,
        WIND_ARGS=wind_args,
        N_CS=max(len(step.invariant), 1),
        N_CW=max(len(wmap.invariant), 1),
        N_CL=n_cl,
        N_P=n_p,
        N_K=n_k,
        TAG=tag,
    )
    src = [
        header,
        f"/* Monte Carlo kernel of the sampled-data loop of {tag}: {monitored.name()}, {wind.name()} and\n"
        f"   the ziggurat's noise, {LANES} runs at a time ({GROUPS} groups of {WIDTH} lanes), "
        f"each with its own p, p_model\n"
        "   and k (the gains, then q). Emitted from their CasADi instruction lists by derive/emit/batch_kernels.py\n"
        "   (render_sampled); see there for what each value class means. */\n",
        _INCLUDES + f'#include "{ZIGGURAT_HEADER}"\n',
        f"#define NACC {n_acc}\n#define ND {n_d}\n#define NW {n_w}\n#define NN {n_n}\n#define LANES {LANES}\n"
        f"#define ROW_NOISE {row_noise}\n{rows}#define STREAM_MAX {STREAM_MAX}\n#define NOISE_BLOCK {NOISE_BLOCK}\n",
        _SAME,
        step.invariants_c(f"step_invariants_lanes_{ts}", "double dt"),
        f"/* the lane invariants (functions of p, p_model, k, dt) of one group of {WIDTH} runs */\n",
        step.lane_invariants_c(
            f"step_lane_invariants_{ts}",
            "const double* restrict p, const double* restrict pm, const double* restrict k",
        ),
        _lanes_agree_c(ts, step),
        f"/* one monitored sampled step of {LANES} runs, each with its own lane invariants cl; fl: the schedule rows\n"
        f"   of d (the same in every lane); same: lanes_agree_{ts}. Always inlined, so that the driver's calls\n"
        "   with a constant schedule are compiled with its flags folded in (IEEE-exact folds only: the same bits) */\n"
        f"static inline __attribute__((always_inline)) void step_{ts}(const double* restrict c, int same, double t, "
        "const double* restrict fl, "
        f"{lanes}) {{\n  " + "\n  ".join(body) + "\n}\n",
        _wind_c(wmap, ts),
        driver,
    ]
    return "\n".join(src)
