"""Fixed-step RK4 over a generated closed loop, as CasADi functions (and their C code).

One step integrates the closed-loop state together with the integrals of the
index integrands L, so every index is an RK4 quadrature, the same on every
evaluation path. The wind ``d`` is held over the step; the control laws are
evaluated inside every RK4 stage, as in a fixed-step block diagram.

Horizons are built from chunks of ``CHUNK`` steps: ``mapaccum`` for the
trajectories, ``fold`` of a monitored step for indices only. The runtime
calls a chunk as often as the horizon needs and single steps for the rest.
This module is used by ``make derive`` (to emit the C source) and by the
runtime (to build the same functions for the CasADi virtual machine).
"""

from __future__ import annotations

import functools
import math

import casadi as ca

from .errors import InputError

#: steps per chunk of the trajectory and index functions
CHUNK = 100

#: layout of the accumulator of the monitored step, after the state xa: the largest |x_v|
#: and |theta| and the lowest y_v reached while admissible, 1 while admissible, the time
#: of the last admissible state
MONITOR = ("max_abs_x", "max_abs_theta", "min_y", "alive", "t_end")

#: the plant state (by its name in the closed loop's state) whose extreme each running value holds
MONITORED_STATES = {"max_abs_x": "x_v", "max_abs_theta": "theta", "min_y": "y_v"}


def state_index(state_names, name: str) -> int:
    """Position of state ``name`` in ``state_names`` (the closed loop's ``state_names`` of the manifest)."""
    try:
        return list(state_names).index(name)
    except ValueError:
        raise InputError(f"the closed loop has no state {name!r}; its states: {', '.join(state_names)}") from None


def initial_monitor(xa0, state_names) -> list:
    """The MONITOR entries before the first step of a run starting at ``xa0`` (closed-loop state first)."""
    i_x, i_th, i_y = _monitored_columns(tuple(state_names))
    start = {
        "max_abs_x": abs(float(xa0[i_x])),
        "max_abs_theta": abs(float(xa0[i_th])),
        "min_y": float(xa0[i_y]),
        "alive": 1.0,
        "t_end": 0.0,
    }
    return [start[m] for m in MONITOR]


@functools.lru_cache(maxsize=64)
def _monitored_columns(state_names: tuple) -> tuple:
    """The positions of the MONITORED_STATES (in MONITOR order) in ``state_names``."""
    return tuple(state_index(state_names, MONITORED_STATES[m]) for m in MONITOR if m in MONITORED_STATES)


def _symbols(closed_loop: ca.Function, n_xa: int) -> tuple:
    """Symbols of the step inputs (xa, t, d, p, p_model, k, dt) of ``closed_loop``, xa of ``n_xa`` entries."""
    return (
        ca.SX.sym("xa", n_xa),
        ca.SX.sym("t"),
        ca.SX.sym("d", closed_loop.size1_in("d")),
        ca.SX.sym("p", closed_loop.size1_in("p")),
        ca.SX.sym("p_model", closed_loop.size1_in("p_model")),
        ca.SX.sym("k", closed_loop.size1_in("k")),
        ca.SX.sym("dt"),
    )


def _rk4(closed_loop: ca.Function, xa, t, d, p, pm, k, dt) -> tuple:
    """The RK4 update of xa = (x, integrals of L) over dt, and the outputs y at its start (first stage)."""
    n = closed_loop.size1_in("x")

    def f(z, tau):
        out = closed_loop(x=z[:n], t=tau, d=d, p=p, p_model=pm, k=k)
        return ca.vertcat(out["xdot"], out["L"]), out["y"]

    k1, y = f(xa, t)
    k2 = f(xa + dt / 2 * k1, t + dt / 2)[0]
    k3 = f(xa + dt / 2 * k2, t + dt / 2)[0]
    k4 = f(xa + dt * k3, t + dt)[0]
    return xa + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4), y


_STEP_NAMES = ["xa", "t", "d", "p", "p_model", "k", "dt"]


def rk4_step(closed_loop: ca.Function, name: str) -> ca.Function:
    """One RK4 step: ``name(xa, t, d, p, p_model, k, dt) -> xa_next``, xa = (x, integrals of L)."""
    syms = _symbols(closed_loop, closed_loop.size1_in("x") + closed_loop.size1_out("L"))
    nxt, _ = _rk4(closed_loop, *syms)
    return ca.Function(name, list(syms), [ca.cse(nxt)], _STEP_NAMES, ["xa_next"])


#: layout of the running values after the state and the outputs in the accumulator of
#: ``signals_step``: 1 while every state so far was admissible, and the MONITORED_STATES
#: extremes over those states
SIGNALS_MONITOR = ("alive", "max_abs_x", "max_abs_theta", "min_y")


def signals_step(
    closed_loop: ca.Function, state_names, position_bound: float, rate_bound: float, name: str
) -> ca.Function:
    """The step of ``trajectory_signals``: ``name(acc, t, d, p, p_model, k, dt) -> acc_next``.

    acc = (xa, y, SIGNALS_MONITOR). acc_next holds the state after the step (not
    frozen when it is inadmissible: the caller cuts the run there), the
    closed-loop outputs y at its start (from the evaluation of its first stage:
    the y of the input is not read), and the running values of
    SIGNALS_MONITOR, which stop at the first inadmissible state (``healthy``, as
    in ``monitored_step``).
    """
    n_xa = closed_loop.size1_in("x") + closed_loop.size1_out("L")
    xa, *rest = _symbols(closed_loop, n_xa)
    nxt, y = _rk4(closed_loop, xa, *rest)
    acc = ca.SX.sym("acc", n_xa + y.size1() + len(SIGNALS_MONITOR))
    alive, max_x, max_th, min_y = (acc[n_xa + y.size1() + i] for i in range(len(SIGNALS_MONITOR)))
    live = (alive > 0) * healthy(nxt, state_names, position_bound, rate_bound)  # 1.0 or 0.0
    out = ca.vertcat(nxt, y, live, *_extremes(nxt, live, (max_x, max_th, min_y), state_names))
    out = ca.cse(ca.substitute(out, xa, acc[:n_xa]))
    return ca.Function(name, [acc, *rest], [out], ["acc", *_STEP_NAMES[1:]], ["acc_next"])


def _extremes(nxt, live, running, state_names) -> list:
    """max|x_v|, max|theta|, min y_v (``running``, MONITORED_STATES) updated by the state ``nxt`` while ``live``."""
    (max_x, max_th, min_y), (i_x, i_th, i_y) = (
        running,
        (state_index(state_names, MONITORED_STATES[m]) for m in ("max_abs_x", "max_abs_theta", "min_y")),
    )
    return [
        ca.if_else(live, ca.fmax(max_x, ca.fabs(nxt[i_x])), max_x),
        ca.if_else(live, ca.fmax(max_th, ca.fabs(nxt[i_th])), max_th),
        ca.if_else(live, ca.fmin(min_y, nxt[i_y]), min_y),
    ]


NOT_FINITE = "a state is not finite"


def admissible_limits(position_bound: float, rate_bound: float) -> list:
    """The divergence criteria: (reason, plant-state names, bound), admissible while |x_i| < bound.

    Besides these, a run has diverged as soon as any state is not finite. The
    monitored step below and the runtime's trajectory check both read this list.
    """
    return [
        ("|theta| >= pi/2 (the pendulum fell)", ("theta",), math.pi / 2),
        ("|alpha| >= pi/2 (the vehicle rolled to the horizontal: no lift)", ("alpha",), math.pi / 2),
        (f"|x| or |y| >= {position_bound} m", ("x_v", "y_v"), position_bound),
        (f"a rate reaches {rate_bound} per s", ("dx_v", "dy_v", "dalpha", "dtheta"), rate_bound),
    ]


def healthy(xa, state_names, position_bound: float, rate_bound: float):
    """1 while the state is admissible (every state finite, every limit of ``admissible_limits`` met).

    Finiteness is tested on the sum of the states, one addition a state
    instead of a test a state: the sum is inf or NaN as soon as one state is
    (comparisons are false for NaN), and finite states only make it overflow
    beyond 1e306, far past every limit. (Tested, as every state being finite,
    by tests/test_compiled.py.) The sum is pairwise (``_pairwise_sum``): a
    chain of one addition a state waits on each addition in turn, and took
    about as long as the rest of the test (make bench).
    """
    ok = ca.fabs(_pairwise_sum([xa[i] for i in range(xa.size1())])) < ca.inf
    for _, names, bound in admissible_limits(position_bound, rate_bound):
        for name in names:
            ok = ok * (ca.fabs(xa[state_index(state_names, name)]) < bound)
    return ok


def _pairwise_sum(terms):
    """The sum of the SX ``terms`` as a balanced tree of additions (depth log2 of their number, not their number)."""
    while len(terms) > 1:
        terms = [terms[i] + terms[i + 1] if i + 1 < len(terms) else terms[i] for i in range(0, len(terms), 2)]
    return terms[0]


def monitored_step(step: ca.Function, state_names, position_bound: float, rate_bound: float, name: str) -> ca.Function:
    """A step that also accumulates max|x|, max|theta|, min y, alive and t_end, and freezes once diverged.

    ``name(acc, t, d, p, p_model, k, dt) -> acc_next`` with acc = (xa, MONITOR).
    """
    n = step.size1_in("xa")
    acc = ca.SX.sym("acc", n + len(MONITOR))
    t = ca.SX.sym("t")
    d = ca.SX.sym("d", step.size1_in("d"))
    p = ca.SX.sym("p", step.size1_in("p"))
    pm = ca.SX.sym("p_model", step.size1_in("p_model"))
    k = ca.SX.sym("k", step.size1_in("k"))
    dt = ca.SX.sym("dt")
    xa = acc[:n]
    max_x, max_th, min_y, alive, t_end = (acc[n + i] for i in range(len(MONITOR)))
    nxt = step(xa, t, d, p, pm, k, dt)
    live = (alive > 0) * healthy(nxt, state_names, position_bound, rate_bound)  # 1.0 or 0.0
    out = ca.vertcat(
        ca.if_else(live, nxt, xa),
        *_extremes(nxt, live, (max_x, max_th, min_y), state_names),
        live,
        ca.if_else(live, t + dt, t_end),
    )
    return ca.Function(
        name, [acc, t, d, p, pm, k, dt], [out], ["acc", "t", "d", "p", "p_model", "k", "dt"], ["acc_next"]
    )


def _named(mapped: ca.Function, base: ca.Function, name: str, shared=("p", "p_model", "k", "dt")) -> ca.Function:
    """``mapped`` under its own name, with the ``shared`` inputs given once, not once a step.

    A mapped function takes every input once per step; the wrapper takes the
    inputs of ``base`` for the shared ones and repeats them, so that callers
    (and the C signature) pass p, k and dt as plain vectors.
    """
    ins, args = [], []
    for i, n in enumerate(mapped.name_in()):
        if n in shared:
            sym = ca.MX.sym(n, base.sparsity_in(i))
            args.append(ca.repmat(sym, 1, mapped.size2_in(i) // base.size2_in(i)))
        else:
            sym = ca.MX.sym(n, mapped.sparsity_in(i))
            args.append(sym)
        ins.append(sym)
    return ca.Function(name, ins, mapped.call(args), mapped.name_in(), mapped.name_out())


def trajectory(step: ca.Function, steps: int, name: str) -> ca.Function:
    """``steps`` steps as mapaccum: ``name(xa, t[1 x steps], d[3 x steps], p, p_model, k, dt) -> xa_next[n x
    steps]``."""
    return _named(step.mapaccum(f"{name}_map", steps), step, name)


def trajectory_signals(step_signals: ca.Function, steps: int, name: str) -> ca.Function:
    """``steps`` signal steps as mapaccum: ``name(acc, t, d, p, p_model, k, dt) -> acc_next[n x steps]``.

    The accumulator is (xa, y, SIGNALS_MONITOR) of ``signals_step``: column j
    holds the state after step j, the closed-loop outputs y at the state before
    it (sample j), and the running divergence flag and extremes, so one pass
    gives what ``trajectory``, then ``signals`` and the divergence check give.
    """
    return _named(step_signals.mapaccum(f"{name}_map", steps), step_signals, name)


def indices(monitored: ca.Function, steps: int, name: str) -> ca.Function:
    """``steps`` monitored steps as fold: ``name(acc, t[1 x steps], d[3 x steps], p, p_model, k, dt) -> acc_next``."""
    return _named(monitored.fold(steps), monitored, name)


def output(closed_loop: ca.Function, name: str) -> ca.Function:
    """The closed-loop outputs y at one sample: ``name(x, t, d, p, p_model, k) -> y``."""
    n = closed_loop.size1_in("x")
    x = ca.SX.sym("x", n)
    t = ca.SX.sym("t")
    d = ca.SX.sym("d", closed_loop.size1_in("d"))
    p = ca.SX.sym("p", closed_loop.size1_in("p"))
    pm = ca.SX.sym("p_model", closed_loop.size1_in("p_model"))
    k = ca.SX.sym("k", closed_loop.size1_in("k"))
    y = closed_loop(x=x, t=t, d=d, p=p, p_model=pm, k=k)["y"]
    return ca.Function(name, [x, t, d, p, pm, k], [ca.cse(y)], ["x", "t", "d", "p", "p_model", "k"], ["y"])


def signals(closed_loop: ca.Function, samples: int, name: str) -> ca.Function:
    """The closed-loop outputs y at ``samples`` samples: ``name(x, t, d, p, p_model, k) -> y`` (map)."""
    base = output(closed_loop, f"{name}_one")
    return _named(base.map(samples), base, name, shared=("p", "p_model", "k"))


def functions(closed_loop: ca.Function, tag: str, state_names, position_bound: float, rate_bound: float) -> dict:
    """Every RK4 function of one controller, by role: step, monitored_step, trajectory, signals_step,
    trajectory_signals, indices, signals.

    ``state_names`` names the entries of the closed loop's state (plant first), as in the manifest.
    ``signals_step`` is the step that ``trajectory_signals`` maps, exported for the outputs at the
    last sample (its y, from the state after the last step): the code the chunks have just run.
    """
    step = rk4_step(closed_loop, f"rk4_step_{tag}")
    mon = monitored_step(step, state_names, position_bound, rate_bound, f"rk4_monitored_step_{tag}")
    sig = signals_step(closed_loop, state_names, position_bound, rate_bound, f"rk4_signals_step_{tag}")
    return {
        "step": step,
        "monitored_step": mon,
        "trajectory": trajectory(step, CHUNK, f"trajectory_{tag}"),
        "signals_step": sig,
        "trajectory_signals": trajectory_signals(sig, CHUNK, f"trajectory_signals_{tag}"),
        "indices": indices(mon, CHUNK, f"indices_{tag}"),
        "signals": signals(closed_loop, CHUNK, f"signals_{tag}"),
    }
