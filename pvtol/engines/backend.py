"""The evaluation path of a closed loop: the Backend interface, its RK4 driver and its buffer checks.

Both paths evaluate the same functions (pvtol/contract/rk4.py): chunks of ``chunk``
RK4 steps (the manifest's, which ``Generated`` checks against pvtol.contract.rk4.CHUNK)
as ``trajectory_<c>`` (mapaccum) and ``indices_<c>`` (fold of the monitored step), and the closed-loop outputs as
``signals_<c>`` (map). The
driver below strings the chunks together for any number of steps; only the
evaluator of a single function differs between the paths.
"""

from __future__ import annotations

import numpy as np

from ..contract import rk4
from ..contract import sampled as sampled_loop
from ..contract.errors import InputError
from ..core.controllers import SAMPLED, designed_on_plant


class Backend:
    """Drives chunked RK4 functions; subclasses provide ``evaluator(controller, role)``.

    An evaluator is bound once to its buffers, ``ev.bind(inputs, out)``, all
    C-contiguous float64 arrays laid out as the function's dense column-major
    arguments (a (rows, n) array holds ``rows`` columns of length n), and then
    called as ``ev.run(rows, out_row)``: the function reads input ``i`` from
    row ``rows[i]`` on and writes its output from row ``out_row`` on. A single
    evaluation on arrays that hold exactly one argument each is ``ev.call(inputs, out)``.
    """

    name = "abstract"
    gen = None

    @property
    def chunk(self) -> int:
        """Steps per chunk of the trajectory and index functions, as generated/ was written with."""
        return int(self.gen.manifest["compiled"]["chunk"])

    def evaluator(self, controller: str, role: str, matched: bool = False):
        """The evaluator of ``role`` of the controller's split loop, or of its loop designed on the plant."""
        raise NotImplementedError

    def wind(self, u, scale) -> np.ndarray:
        """The wind d (n x 3) of uniform numbers u (n x 3): generated ``wind_from_uniform``
        (derive/control/crosswind.py).

        This one evaluates it in the CasADi virtual machine; the compiled path
        runs the C of generated/wind.c. Both give the same bits.
        """
        u = _f64(u)
        scale = _f64(scale).reshape(-1)
        if u.shape[0] == 0:
            return np.zeros((0, scale.size))
        fn = self.gen.load("wind_from_uniform").map(u.shape[0])
        d = fn(u.T, np.repeat(scale[:, None], u.shape[0], axis=1))
        return np.ascontiguousarray(np.asarray(d, dtype=float).T)

    def output_size(self, controller: str) -> int:
        """Number of closed-loop outputs y: the manifest's ``output_names`` (``self.gen`` is the backend's
        Generated)."""
        return len(self.gen.controller(controller)["output_names"])

    # -- trajectories ------------------------------------------------------
    def trajectory(self, controller, n_steps, xa0, t, d, p, p_model, k, dt) -> np.ndarray:
        """States after each of ``n_steps`` steps, (n_steps, n); plant at ``p``, controller at ``p_model``.

        With p_model equal to p this runs the loop designed on the plant (``closed_loop_<tag>_matched``),
        as do ``outputs`` and ``indices``.
        """
        ev = self.evaluator(controller, "trajectory", designed_on_plant(p, p_model))
        buf = np.empty((self._padded_steps(n_steps) + 1, xa0.size))  # row 0: xa0, row j: state after step j
        buf[0] = xa0
        self._accumulate(ev, n_steps, buf, t, d, p, p_model, k, dt)
        return buf[1 : n_steps + 1]

    def _padded_steps(self, n_steps) -> int:
        """``n_steps`` rounded up to whole chunks."""
        return -(-n_steps // self.chunk) * self.chunk

    def _accumulate(self, ev, n_steps, buf, t, d, p, p_model, k, dt):
        """Run the chunked mapaccum ``ev`` over ``n_steps`` steps: row 0 of ``buf`` the start, row j + 1 after step j.

        Step j starts at t[j] with the wind d[j]; ``t`` (and ``d``) may hold more rows than the steps, and
        are padded with their last row to whole chunks if they hold fewer (the padded steps are not returned).
        """
        chunk, rows = self.chunk, self._padded_steps(n_steps)
        ev.bind([buf, _padded(t, rows), _padded(d, rows), _f64(p), _f64(p_model), _f64(k), np.array([float(dt)])], buf)
        for r in range(0, rows, chunk):
            ev.run([r, r, r, 0, 0, 0, 0], r + 1)

    def trajectory_signals(self, controller, n_steps, xa0, t, d, p, p_model, k, dt, sampled=False) -> tuple:
        """``trajectory``, the outputs and the divergence check in one pass (``trajectory_signals_<c>``).

        ``t`` holds the n_steps + 1 sample times (step j from t[j]; t[n_steps] the end), ``d`` the
        wind of each step. Returns views of one buffer:

        X (n_steps + 1, n)
            Row 0 is ``xa0``, row j the state after step j.
        Y (n_steps + 1, ny)
            Row j the closed-loop outputs at sample j, with the wind of step j (of the last step at
            the end), from the first stage of step j: the last from one more ``signals_step`` on the
            state after the last step (the rest of that step is not returned).
        M (n_steps + 1, 4)
            Row j the running values of pvtol.contract.rk4.SIGNALS_MONITOR over samples 0 .. j: alive
            (1.0 while every state was admissible), then max|x_v|, max|theta| and min y_v over the
            admissible ones. Row 0 assumes ``xa0`` admissible.

        With ``sampled`` the sampled-data loop runs (pvtol/contract/sampled.py): ``d`` holds its
        per-step rows (``D_ROWS``), ``k`` the gains and then the implementation's numbers q, and
        Y the held signals then the input the plant receives.
        """
        matched = SAMPLED if sampled else designed_on_plant(p, p_model)
        ev = self.evaluator(controller, "trajectory_signals", matched)
        info = self.gen.controller(controller)
        names = info["state_names"]
        n, n_y = xa0.size, self.output_size(controller)
        if sampled:
            names = sampled_state_names(info)
            n_y = len(info["sampled"]["output_names"]) + 2
        t = _f64(t)
        if isinstance(n_steps, bool) or not isinstance(n_steps, (int, np.integer)) or n_steps < 1:
            raise InputError(f"n_steps = {n_steps!r} must be an integer >= 1")
        if t.shape != (n_steps + 1,):
            raise InputError(f"t has shape {t.shape}; expected the {n_steps + 1} sample times of {n_steps} steps")
        # row j + 1: (state after step j, outputs at sample j, monitor); the row after the last: the final outputs
        buf = np.empty((self._padded_steps(n_steps) + 2, n + n_y + len(rk4.SIGNALS_MONITOR)))
        buf[0, :n] = xa0
        buf[0, n : n + n_y] = 0.0  # not read
        start = rk4.initial_monitor(xa0, names)  # in MONITOR order
        buf[0, n + n_y :] = [start[i] for i in _SIGNALS_FROM_MONITOR]
        self._accumulate(ev, n_steps, buf, t, d, p, p_model, k, dt)  # t[n_steps] too: bound for the last sample
        # the outputs at the last sample: the y of one more step from it (t[n_steps], the wind of the last step),
        # into row n_steps + 1, whose state and monitor are not returned; on the buffers the chunks were bound to,
        # and with the code they have just run (not another function's, cold after them)
        last = self.evaluator(controller, "signals_step", matched)
        last.bind_as(ev)
        last.run([n_steps, n_steps, n_steps - 1, 0, 0, 0, 0], n_steps + 1)
        return buf[: n_steps + 1, :n], buf[1 : n_steps + 2, n : n + n_y], buf[: n_steps + 1, n + n_y :]

    def outputs(self, controller, X, t, d, p, p_model, k) -> np.ndarray:
        """Closed-loop outputs y at the samples (rows of X), (m, ny)."""
        ev = self.evaluator(controller, "signals", designed_on_plant(p, p_model))
        chunk = self.chunk
        m = X.shape[0]
        rows = -(-m // chunk) * chunk
        out = np.empty((rows, self.output_size(controller)))
        ev.bind([_padded(X, rows), _padded(t, rows), _padded(d, rows), _f64(p), _f64(p_model), _f64(k)], out)
        for r in range(0, rows, chunk):
            ev.run([r, r, r, 0, 0, 0], r)
        return out[:m]

    def indices(self, controller, n_steps, xa0, t, d, p, p_model, k, dt, sampled=False) -> np.ndarray:
        """Final accumulator (xa, max|x|, max|theta|, alive, t_end) of the monitored steps (``sampled``: as above)."""
        n = xa0.size
        chunk = self.chunk
        acc = np.empty((2, n + len(rk4.MONITOR)))  # the accumulator ping-pongs between the rows
        info = self.gen.controller(controller)
        acc[0] = initial_accumulator(xa0, sampled_state_names(info) if sampled else info["state_names"])
        t, d = _f64(t), _f64(d)
        shared = [_f64(p), _f64(p_model), _f64(k), np.array([float(dt)])]
        full, rem = divmod(n_steps, chunk)
        matched = SAMPLED if sampled else designed_on_plant(p, p_model)
        row = 0
        for role, count, stride in (("indices", full, chunk), ("monitored_step", rem, 1)):
            if not count:
                continue
            ev = self.evaluator(controller, role, matched)
            ev.bind([acc, t, d, *shared], acc)
            first = 0 if role == "indices" else full * chunk
            for c in range(count):
                ev.run([row, first + c * stride, first + c * stride, 0, 0, 0, 0], 1 - row)
                row = 1 - row
        return acc[row].copy()


def sampled_state_names(info) -> list:
    """The state names of the sampled loop of a controller (``info``: its manifest entry), before the integrals."""
    n_plant = len(info["state_names"]) - info["observer_states"]
    return sampled_loop.state_names(info["state_names"][:n_plant], info["sampled"])


def initial_accumulator(xa0, state_names) -> np.ndarray:
    """The accumulator (xa, MONITOR) of the monitored step before the first step.

    Parameters
    ----------
    xa0 : array_like
        Closed-loop state and index integrals at t = 0.
    state_names : list of str
        Names of the closed-loop states (the manifest's ``state_names``).

    Returns
    -------
    ndarray
    """
    xa0 = np.asarray(xa0, dtype=float)
    return np.concatenate([xa0, rk4.initial_monitor(xa0, state_names)])


#: the position in rk4.MONITOR of each entry of rk4.SIGNALS_MONITOR (trajectory_signals' running values)
_SIGNALS_FROM_MONITOR = tuple(rk4.MONITOR.index(m) for m in rk4.SIGNALS_MONITOR)


def _f64(a):
    return np.ascontiguousarray(a, dtype=float)


def _padded(a, rows):
    """``a`` with its last row repeated up to ``rows`` rows (C-contiguous); as it is if it has as many or more."""
    if a.shape[0] == 0 or a.shape[0] >= rows:
        return np.ascontiguousarray(a, dtype=float)
    out = np.empty((rows, *a.shape[1:]))  # one copy, whatever the layout of a
    out[: a.shape[0]] = a
    out[a.shape[0] :] = a[-1]
    return out


def check_buffers(name, arg_names, shapes, arrays) -> list:
    """Check buffers against the dense arguments they are bound to; the number of rows of each.

    Argument i, of shape ``shapes[i]`` = (nrow, ncol), is read (or written) as
    ncol rows of length nrow from a C-contiguous float64 buffer: a (rows, nrow)
    array, or a 1-D array (rows of length 1 if nrow == 1, else exactly the
    nrow values of a single vector). Raises ValueError naming the argument
    when a buffer has another dtype, layout or row length, or too few rows.
    """
    if len(arrays) != len(shapes):
        raise InputError(f"{name}: {len(arrays) - 1} inputs, expected {len(shapes) - 1}")
    rows = []
    for arg, (nrow, ncol), a in zip(arg_names, shapes, arrays):
        if not isinstance(a, np.ndarray) or a.dtype != np.float64 or not a.flags.c_contiguous:
            raise InputError(f"{name}: buffers must be C-contiguous float64 ({arg} is not)")
        if a.ndim == 2:
            n_rows, width = a.shape
        elif a.ndim == 1:
            n_rows, width = (a.size, 1) if nrow == 1 else (1, a.size)
        else:
            raise InputError(f"{name}: {arg} has shape {a.shape}; expected a 1-D or 2-D buffer")
        if width != nrow or n_rows < ncol:
            want = f"({nrow},)" if ncol == 1 and nrow > 1 else f"(>= {ncol}, {nrow})"
            raise InputError(
                f"{name}: {arg} has shape {a.shape}; the function takes {nrow} x {ncol} "
                f"values: a buffer of shape {want}"
            )
        rows.append(n_rows)
    return rows


def check_whole(name, arg_names, shapes, arrays) -> None:
    """Check arrays for one evaluation (``call``): array i holds exactly argument i's nrow x ncol values.

    Each must be a C-contiguous float64 array of that size (any shape), the last (the output) writable;
    else a ValueError naming the argument.
    """
    if len(arrays) != len(shapes):
        raise InputError(f"{name}: {len(arrays) - 1} inputs, expected {len(shapes) - 1}")
    for arg, (nrow, ncol), a in zip(arg_names, shapes, arrays):
        if not (isinstance(a, np.ndarray) and a.dtype == np.float64 and a.flags.c_contiguous and a.size == nrow * ncol):
            raise InputError(
                f"{name}: {arg} must be a C-contiguous float64 array of {nrow * ncol} values; got {_describe(a)}"
            )
    if not arrays[-1].flags.writeable:
        raise InputError(f"{name}: the array for its output {arg_names[-1]} is read-only")


def _describe(a) -> str:
    """What ``a`` is, for an error message: its dtype, shape and layout, or its type."""
    if not isinstance(a, np.ndarray):
        return f"a {type(a).__name__}"
    layout = "C-contiguous" if a.flags.c_contiguous else "not C-contiguous"
    return f"{a.dtype} of shape {a.shape}, {layout}"


def check_rows(name, arg_names, shapes, rows, starts):
    """Every argument read from row ``starts[i]`` on fits in its buffer (else ValueError)."""
    for arg, (_, ncol), n_rows, r in zip(arg_names, shapes, rows, starts):
        if r < 0 or r + ncol > n_rows:
            raise InputError(f"{name}: {arg} would use rows {r}..{r + ncol - 1} of a buffer of {n_rows} rows")


def check_backend(backend, gen):
    """``backend`` if it is None or a Backend over ``gen``; else a ValueError.

    A backend evaluates the functions of the Generated it was built for; used
    with another one, it would run another model (another number of
    parameters, say), so it is refused.
    """
    if backend is None:
        return None
    if not isinstance(backend, Backend):
        raise InputError(
            f"backend = {backend!r} is not a pvtol.engines.backend.Backend; pass e.g. "
            "pvtol.engines.vm.VirtualMachine(generated) or set PVTOL_BACKEND=vm|c"
        )
    own = backend.gen
    if own is not gen and (own is None or own.directory != gen.directory or own.fingerprint != gen.fingerprint):
        where = "nothing" if own is None else f"{own.directory} (manifest {own.fingerprint[:12]}...)"
        raise InputError(
            f"backend {backend.name} was built for {where}, not for the generated/ in use, "
            f"{gen.directory} (manifest {gen.fingerprint[:12]}...): build it for that one, "
            "e.g. pvtol.engines.backend.default_backend(generated)"
        )
    return backend
