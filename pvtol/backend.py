"""Evaluation paths of the closed loop: the CasADi virtual machine and compiled C.

Both paths evaluate the same functions (derive/rk4.py): chunks of ``CHUNK``
RK4 steps as ``trajectory_<c>`` (mapaccum) and ``indices_<c>`` (fold of the
monitored step), and the closed-loop outputs as ``signals_<c>`` (map). The
driver below strings the chunks together for any number of steps; only the
evaluator of a single function differs between the paths.
"""

from __future__ import annotations

import os
import warnings

import numpy as np

from .derive import rk4

from .controllers import function_name, tag

CHUNK = rk4.CHUNK


class Backend:
    """Drives chunked RK4 functions; subclasses provide ``evaluator(controller, role)``.

    An evaluator is bound once to its buffers, ``ev.bind(inputs, out)``, all
    C-contiguous float64 arrays laid out as the function's dense column-major
    arguments (a (rows, n) array holds ``rows`` columns of length n), and then
    called as ``ev.run(rows, out_row)``: the function reads input ``i`` from
    row ``rows[i]`` on and writes its output from row ``out_row`` on.
    """

    name = "abstract"

    def evaluator(self, controller: str, role: str):
        raise NotImplementedError

    def wind(self, u, scale) -> np.ndarray:
        """The wind d (n x 3) of uniform numbers u (n x 3): generated ``wind_from_uniform`` (derive/wind.py).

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
        """Number of closed-loop outputs y (``self.gen`` is the Generated of the backend)."""
        return self.gen.load(function_name(controller)).size1_out("y")

    # -- trajectories ------------------------------------------------------
    def trajectory(self, controller, n_steps, xa0, t, d, p, k, dt) -> np.ndarray:
        """States after each of ``n_steps`` steps, (n_steps, n)."""
        ev = self.evaluator(controller, "trajectory")
        full, rem = divmod(n_steps, CHUNK)
        chunks = full + (1 if rem else 0)
        buf = np.empty((chunks * CHUNK + 1, xa0.size))  # row 0: xa0, row j: state after step j
        buf[0] = xa0
        tt = _padded(t, chunks * CHUNK)
        dd = _padded(d, chunks * CHUNK)
        ev.bind([buf, tt, dd, _f64(p), _f64(k), np.array([float(dt)])], buf)
        for c in range(chunks):
            ev.run([c * CHUNK, c * CHUNK, c * CHUNK, 0, 0, 0], c * CHUNK + 1)
        return buf[1:n_steps + 1]

    def outputs(self, controller, X, t, d, p, k) -> np.ndarray:
        """Closed-loop outputs y at the samples (rows of X), (m, ny)."""
        ev = self.evaluator(controller, "signals")
        m = X.shape[0]
        rows = -(-m // CHUNK) * CHUNK
        out = np.empty((rows, self.output_size(controller)))
        ev.bind([_padded(X, rows), _padded(t, rows), _padded(d, rows), _f64(p), _f64(k)], out)
        for r in range(0, rows, CHUNK):
            ev.run([r, r, r, 0, 0], r)
        return out[:m]

    def indices(self, controller, n_steps, xa0, t, d, p, k, dt) -> np.ndarray:
        """Final accumulator (xa, max|x|, max|theta|, alive, t_end) of the monitored steps."""
        n = xa0.size
        acc = np.empty((2, n + len(rk4.MONITOR)))  # the accumulator ping-pongs between the rows
        acc[0] = initial_accumulator(xa0)
        t, d = _f64(t), _f64(d)
        shared = [_f64(p), _f64(k), np.array([float(dt)])]
        full, rem = divmod(n_steps, CHUNK)
        row = 0
        for role, count, stride in (("indices", full, CHUNK), ("monitored_step", rem, 1)):
            if not count:
                continue
            ev = self.evaluator(controller, role)
            ev.bind([acc, t, d, *shared], acc)
            first = 0 if role == "indices" else full * CHUNK
            for c in range(count):
                ev.run([row, first + c * stride, first + c * stride, 0, 0, 0], 1 - row)
                row = 1 - row
        return acc[row].copy()


def initial_accumulator(xa0) -> np.ndarray:
    """The accumulator (xa, MONITOR) of the monitored step before the first step."""
    xa0 = np.asarray(xa0, dtype=float)
    return np.concatenate([xa0, [abs(xa0[0]), abs(xa0[3]), 1.0, 0.0]])


def _f64(a):
    return np.ascontiguousarray(a, dtype=float)


def _padded(a, rows):
    """``a`` with its last row repeated up to ``rows`` rows (C-contiguous)."""
    a = np.ascontiguousarray(a, dtype=float)
    if a.shape[0] == rows:
        return a
    pad = np.repeat(a[-1:], rows - a.shape[0], axis=0)
    return np.ascontiguousarray(np.concatenate([a, pad]))


class _VMEvaluator:
    """Evaluates a casadi.Function in the virtual machine on slices of bound buffers."""

    def __init__(self, fn):
        self.fn = fn
        self.shapes = [fn.size_in(i) for i in range(fn.n_in())]
        self.out_shape = fn.size_out(0)

    def bind(self, inputs, out):
        self.inputs, self.out = inputs, out

    def run(self, rows, out_row):
        args = []
        for a, r, (nr, nc) in zip(self.inputs, rows, self.shapes):
            flat = a.reshape(-1)
            width = a.shape[1] if a.ndim == 2 else 1
            args.append(flat[r * width:r * width + nr * nc].reshape((nr, nc), order="F"))
        res = np.asarray(self.fn(*args), dtype=float).reshape(-1, order="F")
        flat = self.out.reshape(-1)
        width = self.out.shape[1] if self.out.ndim == 2 else 1
        flat[out_row * width:out_row * width + res.size] = res


class VirtualMachine(Backend):
    """CasADi's virtual machine: the functions of derive/rk4.py built from generated/ in-process."""

    name = "casadi-vm"

    def __init__(self, gen):
        self.gen = gen
        self._fns = {}

    def functions(self, controller) -> dict:
        if controller not in self._fns:
            cl = self.gen.load(function_name(controller))
            sim = self.gen.design["simulation"]
            self._fns[controller] = rk4.functions(cl, tag(controller), sim["position_bound"], sim["rate_bound"])
        return self._fns[controller]

    def evaluator(self, controller, role):
        return _VMEvaluator(self.functions(controller)[role])


_FALLBACK_WARNED = False


def default_backend(gen) -> Backend:
    """Compiled C when a compiler works (or ``PVTOL_BACKEND=c``), else the VM, said once."""
    global _FALLBACK_WARNED
    choice = os.environ.get("PVTOL_BACKEND", "auto")
    if choice not in ("auto", "c", "vm"):
        raise ValueError(f"PVTOL_BACKEND={choice!r}; allowed: auto, c, vm")
    if choice == "vm":
        return VirtualMachine(gen)
    from .compiled import CompilerUnavailable, compiled_backend

    try:
        return compiled_backend(gen)
    except CompilerUnavailable as exc:
        if choice == "c":
            raise
        if not _FALLBACK_WARNED:
            warnings.warn(f"pvtol: {exc}; falling back to the CasADi virtual machine", RuntimeWarning, stacklevel=2)
            _FALLBACK_WARNED = True
        return VirtualMachine(gen)
