"""The tuning objective: weighted indices of the 30 s scenario, and their exact gradient in the gains.

For one run (a plant ``p``, the controller's model ``p_model``, a crosswind
sequence ``d``) the objective is ``J = sum_i w_i * index_i`` at the end of
the horizon, where the indices are the integrals accumulated by the *same*
monitored RK4 fold that ``pvtol.montecarlo`` runs (pvtol/contract/rk4.py: the chunk
function ``indices_<c>`` of ``CHUNK`` steps, built from the generated closed
loop), folded over the whole horizon. Its gradient with respect to the gain
vector ``k`` is CasADi's reverse-mode automatic differentiation of that fold:
the reverse sweep of a fold runs the adjoint of the step backwards over the
stored accumulators of each step (one state vector a step, 3000 x 34 doubles
for the scenario), so memory stays small and the gradient is exact up to
rounding. Both functions are written to C by CasADi's code generator and
compiled into the compile cache (pvtol/engines/compiled.py), as the forward path is.

Nothing of the model or the laws is retyped here: every formula comes from
generated/ through pvtol/contract/rk4.py's builders.

Under an implementation model with a sample period (pvtol.core.implementation)
the fold is the sampled-data loop's (pvtol/contract/sampled.py) and its gains
input is ``kq = (k, q)``: the discrete observer's entries of q are built
symbolically from the generated ``observer_matrices_<c>`` at (p_model, k) by
``implementation.discrete_observer``, so dJ/dk goes through the observer's
discretization too; the rest of q (lags, limits, quantization) does not depend
on k. Only the forward-Euler discretization is differentiated so (the zero-order
hold's matrix exponential is not built symbolically).
"""

from __future__ import annotations

import hashlib
import os
import threading
import warnings
from concurrent.futures import ThreadPoolExecutor

import casadi as ca
import numpy as np

from ...contract import rk4, sampled
from ...contract.errors import InputError
from ...core import implementation
from ...core.controllers import SAMPLED, tag
from ...engines.backend import initial_accumulator, sampled_state_names
from ...engines.compiled import CFunction
from ...engines.toolchain import CompilerUnavailable, cache_dir, load_library
from ...engines.vm import VirtualMachine

#: the index of ``[tuning]`` weight ``w_<name>`` of design.toml
WEIGHTED = ("int_alpha_sq", "ise_ey", "int_u1_sq", "int_u2_sq")


def weight_vector(gen, controller, weights=None) -> np.ndarray:
    """Weights over the controller's ``index_names`` (0 for indices outside WEIGHTED).

    Parameters
    ----------
    gen : pvtol.Generated
    controller : str
    weights : dict, optional
        {index name: weight >= 0} replacing design.toml's ``[tuning] w_<index>``.
    """
    from ...core.validation import finite_scalar

    names = gen.controller(controller)["index_names"]
    given = {n: gen.design["tuning"][f"w_{n}"] for n in WEIGHTED}
    if weights is not None:
        if not isinstance(weights, dict):
            raise InputError(
                f"weights = {weights!r}; allowed: a dict {{index: weight}} with indices from {', '.join(WEIGHTED)}"
            )
        for key, value in weights.items():
            if key not in WEIGHTED:
                raise InputError(f"unknown index {key!r} in weights; allowed: {', '.join(WEIGHTED)}")
            v = finite_scalar(f"weights[{key!r}]", value)
            if v < 0:
                raise InputError(f"weights[{key!r}] = {value!r}; allowed: a number >= 0")
            given[key] = v
        if not any(given[n] > 0 for n in WEIGHTED):
            raise InputError("weights: every weight is 0; allowed: at least one weight > 0")
    return np.array([given.get(n, 0.0) for n in names], dtype=float)


#: flags added to the tuning functions' build: gcc 12.2 with AVX-512 (-march=native on an AMD EPYC with avx512f, or
#: -march=x86-64-v4) loop-vectorizes the sampled loop's tune_J_<c> and tune_grad_<c> into code that returns zeros
#: where the CasADi VM gives the objective (every run then reads as diverged at t = 0); -O1, -mno-avx512f and
#: -fno-tree-loop-vectorize each give the VM's numbers. The functions are scalar code whose loops are copies of a
#: few entries: nothing is lost. tests/test_tuning.py checks the compiled functions against the VM.
TUNE_CFLAGS = ("-fno-tree-loop-vectorize",)


def check_differentiable(impl) -> None:
    """Refuse (ValueError) an implementation model whose objective is not differentiated (``build_functions``)."""
    if impl is not None and not impl.ideal and impl.discretization != "forward-euler":
        raise InputError(
            f"discretization = {impl.discretization!r}: the tuning gradient differentiates the "
            "discrete observer of 'forward-euler' only (the zero-order hold's matrix exponential "
            "is not built symbolically); allowed under tune: 'forward-euler'"
        )


def sampled_q(gen, controller, pm, k, impl, tail):
    """q of the sampled step as an expression of (p_model, k): the discrete observer's entries on their patterns
    (``implementation.discrete_observer`` of the generated ``observer_matrices_<c>``), then ``tail``, the numbers
    of q that do not depend on the gains (``implementation.q_vector``'s lags, limits and quantization steps)."""
    check_differentiable(impl)
    entry = gen.controller(controller)["sampled"]
    pat = entry["patterns"]
    parts = []
    if pat["Phi"]:
        out = gen.load(entry["observer_matrices_function"])(p_model=pm, k=k)
        T = impl.sample_period
        if impl.estimator == "current":  # the observers' model, and the current estimator's gain as an expression
            model = gen.load(entry["observer_model_function"])(p_model=pm, k=k)
            mats = implementation.discrete_observer(
                model["A_model"], model["B_known"], out["B_nu"], T, impl.delay, "forward-euler"
            )
            gain = implementation.current_gain_forward_euler(
                out["A_o"],
                implementation.constant_observer_model(gen, controller),
                implementation.estimate_matrix(gen, controller),
                implementation.observer_blocks(gen, controller),
                T,
            )
        else:
            mats = implementation.discrete_observer(
                out["A_o"], out["B_m"], out["B_nu"], T, impl.delay, impl.discretization
            )
            gain = {}
        for key, M in zip(("Phi", "Gamma_m", "Gamma_0", "Gamma_1"), mats):
            parts += [M[r, c] for r, c in pat[key]]
        parts += [gain.get((r, c), ca.DM(0.0)) for r, c in pat["L"]]  # zero in the predictive form
    return ca.vertcat(*parts, ca.DM(np.asarray(tail, dtype=float)))


def q_tail(gen, controller, pm, k, impl) -> np.ndarray:
    """The entries of ``implementation.q_vector`` after the discrete observer's (they do not depend on k)."""
    pat = gen.controller(controller)["sampled"]["patterns"]
    n_obs = sum(len(pat[key]) for key in sampled.PATTERNS)
    return implementation.q_vector(gen, controller, pm, k, impl)[n_obs:]


def build_functions(gen, controller, steps: int, impl=None, tail=None) -> dict:
    """CasADi functions of one run over ``steps`` steps: ``J`` and ``grad`` (MX, over generated functions).

    ``tune_J_<c>(acc0, t[1 x steps], d[3 x steps], p, p_model, k, dt, w) -> [J, alive, t_end]`` and
    ``tune_grad_<c>(...) -> [J, alive, t_end, dJ/dk]`` (dJ/dk over every entry of k; the integrals of a
    diverged run stop when it diverges, t_end says when). With a sampled
    ``impl`` (pvtol.core.implementation.Implementation) the sampled-data loop's fold, d of its
    ``sampled.D_ROWS`` rows, and the step's q from (p_model, k) (``sampled_q``, with ``tail``).
    """
    sampled = impl is not None and not impl.ideal
    fns = VirtualMachine(gen).functions(controller, SAMPLED if sampled else False)
    chunk_fn, step_fn = fns["indices"], fns["monitored_step"]
    chunk = chunk_fn.size2_in(1)
    full, rem = divmod(steps, chunk)
    n_acc = chunk_fn.size1_in(0)
    info = gen.controller(controller)
    n_x = len(sampled_state_names(info) if sampled else info["state_names"])
    n_i = len(info["index_names"])
    acc0 = ca.MX.sym("acc0", n_acc)
    t = ca.MX.sym("t", 1, steps)
    d = ca.MX.sym("d", chunk_fn.size1_in(2), steps)
    p = ca.MX.sym("p", chunk_fn.size1_in(3))
    pm = ca.MX.sym("p_model", chunk_fn.size1_in(4))
    k = ca.MX.sym("k", len(info["gain_names"]) if sampled else chunk_fn.size1_in(5))
    kq = ca.vertcat(k, sampled_q(gen, controller, pm, k, impl, tail)) if sampled else k
    dt = ca.MX.sym("dt")
    w = ca.MX.sym("w", n_i)
    acc = acc0
    # the chunks, then single steps for the rest; a fold takes the per-step inputs side by side
    for fn, count, lo, hi in ((chunk_fn, full, 0, full * chunk), (step_fn, rem, full * chunk, steps)):
        if count:
            rep = lambda s, count=count: ca.repmat(s, 1, count)  # noqa: E731
            acc = fn.fold(count)(acc, t[:, lo:hi], d[:, lo:hi], rep(p), rep(pm), rep(kq), rep(dt))
    J = ca.dot(w, acc[n_x : n_x + n_i])
    alive = acc[n_acc - len(rk4.MONITOR) + rk4.MONITOR.index("alive")]
    t_end = acc[n_acc - len(rk4.MONITOR) + rk4.MONITOR.index("t_end")]
    c = tag(gen, controller)
    ins, names = [acc0, t, d, p, pm, k, dt, w], ["acc0", "t", "d", "p", "p_model", "k", "dt", "w"]
    return {
        "J": ca.Function(f"tune_J_{c}", ins, [ca.vertcat(J, alive, t_end)], names, ["out"]),
        "grad": ca.Function(f"tune_grad_{c}", ins, [ca.vertcat(J, alive, t_end, ca.gradient(J, k))], names, ["out"]),
    }


def c_source(fns: dict, stem: str) -> str:
    """C source of the tuning functions (CasADi's code generator), deterministic for given functions."""
    cg = ca.CodeGenerator(f"{stem}.c", {"with_header": False})
    for fn in fns.values():
        cg.add(fn)
    return cg.dump()


class RunSet:
    """The runs of an objective: plants x wind seeds, each evaluated by compiled J and gradient.

    Parameters
    ----------
    gen : pvtol.Generated
    controller : str
    plants : list of ndarray
        Plant parameter vectors (each run uses one).
    p_model : ndarray
        The controller's model of the parameters (the same for every run).
    winds : list of ndarray (steps, 3)
        Wind sequences (each plant runs each); with ``impl``, each run's per-step input
        of the sampled loop instead (``implementation.step_inputs``: wind, noise, schedule).
    xa0 : ndarray
        Initial closed-loop state with zero integrals (the continuous loop's; with ``impl``
        the sampled loop's state is made from its plant part).
    dt : float
    weights : ndarray
        Over the controller's index names (``weight_vector``).
    threads : int, optional
        Worker threads (default: every core).
    impl : pvtol.core.implementation.Implementation, optional
        The implementation model of the runs (default: the continuous loop); with a
        sample period, forward Euler only (``check_differentiable``).
    """

    def __init__(self, gen, controller, plants, p_model, winds, xa0, dt, weights, threads=None, impl=None):
        self.gen, self.controller = gen, controller
        steps = winds[0].shape[0]
        self.steps = steps
        self.impl = None if impl is None or impl.ideal else impl
        self.p_model = np.ascontiguousarray(p_model, dtype=float)
        info = gen.controller(controller)
        if self.impl is not None:
            from ..simulation import sampled_initial_state

            check_differentiable(self.impl)
            from ...core.gains import default_gains

            # the tail of q does not depend on the gains: taken at the default ones
            tail = q_tail(gen, controller, self.p_model, default_gains(gen, controller), self.impl)
            self.fns = build_functions(gen, controller, steps, self.impl, tail)
            self.acc0 = initial_accumulator(sampled_initial_state(gen, controller, xa0), sampled_state_names(info))
        else:
            self.fns = build_functions(gen, controller, steps)
            self.acc0 = initial_accumulator(xa0, info["state_names"])
        self.plants = [np.ascontiguousarray(p, dtype=float) for p in plants]
        self.winds = [np.ascontiguousarray(w, dtype=float) for w in winds]
        self.t = np.ascontiguousarray(dt * np.arange(steps))
        self.dt = np.array([float(dt)])
        self.w = np.ascontiguousarray(weights, dtype=float)
        self.n_k = self.fns["grad"].size1_in(5)
        self.threads = threads or os.cpu_count() or 1
        self._local = threading.local()
        self.lib = None
        self.path = "casadi-vm"
        try:
            self.lib = self._compile()
        except CompilerUnavailable as exc:
            warnings.warn(
                f"pvtol: the tuning gradient is not compiled ({exc}); using the CasADi virtual machine",
                RuntimeWarning,
                stacklevel=2,
            )

    def _compile(self):
        src = c_source(self.fns, f"tune_{tag(self.gen, self.controller)}")
        digest = hashlib.sha256(src.encode()).hexdigest()[:16]
        directory = cache_dir() / "tuning"
        directory.mkdir(parents=True, exist_ok=True)
        path = directory / f"tune_{tag(self.gen, self.controller)}_{self.steps}_{digest}.c"
        if not path.is_file() or path.read_text() != src:
            tmp = path.with_suffix(f".c.{os.getpid()}.tmp")
            tmp.write_text(src)
            os.replace(tmp, path)
        lib_path, lib = load_library(path, extra=TUNE_CFLAGS)
        self.path = f"compiled C ({lib_path.name})"
        return lib

    @property
    def runs(self) -> list:
        """(plant index, wind index) of every run, in the order the sums are taken."""
        return [(i, j) for i in range(len(self.plants)) for j in range(len(self.winds))]

    def _evaluator(self, role):
        cache = getattr(self._local, "ev", None)
        if cache is None:
            cache = self._local.ev = {}
        if role not in cache:
            fn = self.fns[role]
            cache[role] = CFunction(self.lib, fn.name()) if self.lib is not None else fn
        return cache[role]

    def _one(self, role, k, run):
        i, j = run
        ev = self._evaluator(role)
        n_out = 3 + (self.n_k if role == "grad" else 0)
        if isinstance(ev, CFunction):
            out = np.empty(n_out)
            ev.bind([self.acc0, self.t, self.winds[j], self.plants[i], self.p_model, k, self.dt, self.w], out)
            ev.run([0] * 8, 0)
            return out
        return np.asarray(
            ev(self.acc0, self.t, self.winds[j].T, self.plants[i], self.p_model, k, self.dt[0], self.w), dtype=float
        ).ravel()

    def evaluate(self, k, gradient=False) -> np.ndarray:
        """Per run [J, alive, t_end] (or [J, alive, t_end, dJ/dk...] with ``gradient``), rows in ``runs`` order."""
        k = np.ascontiguousarray(k, dtype=float)
        role = "grad" if gradient else "J"
        runs = self.runs
        if self.threads == 1 or len(runs) == 1 or self.lib is None:
            return np.array([self._one(role, k, r) for r in runs])
        with ThreadPoolExecutor(max_workers=self.threads) as pool:
            return np.array(list(pool.map(lambda r: self._one(role, k, r), runs)))
