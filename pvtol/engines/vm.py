"""The CasADi virtual machine as a Backend: the RK4 functions of pvtol/contract/rk4.py built in-process."""

from __future__ import annotations

import numpy as np

from ..contract import rk4, sampled
from ..core.controllers import SAMPLED, function_name, tag
from .backend import Backend, check_buffers, check_rows, check_whole


class _VMEvaluator:
    """Evaluates a casadi.Function in the virtual machine on slices of bound buffers."""

    def __init__(self, fn):
        self.fn = fn
        self.shapes = [fn.size_in(i) for i in range(fn.n_in())]
        self.out_shape = fn.size_out(0)
        self._names = fn.name_in() + fn.name_out()[:1]

    def bind(self, inputs, out):
        self._rows = check_buffers(self.fn.name(), self._names, [*self.shapes, self.out_shape], [*inputs, out])
        self.inputs, self.out = inputs, out

    def bind_as(self, other):
        """Bind to the buffers of ``other`` (a _VMEvaluator; as ``CFunction.bind_as``)."""
        self.bind(other.inputs, other.out)

    def call(self, inputs, out):
        """One evaluation on whole arrays (as ``CFunction.call``), none of them kept bound."""
        check_whole(self.fn.name(), self._names, [*self.shapes, self.out_shape], [*inputs, out])
        res = self.fn(*[a.reshape(-1).reshape((nr, nc), order="F") for a, (nr, nc) in zip(inputs, self.shapes)])
        out.reshape(-1)[:] = np.asarray(res, dtype=float).reshape(-1, order="F")  # out: C-contiguous, its size

    def run(self, rows, out_row):
        check_rows(self.fn.name(), self._names, [*self.shapes, self.out_shape], self._rows, [*rows, out_row])
        args = []
        for a, r, (nr, nc) in zip(self.inputs, rows, self.shapes):
            flat = a.reshape(-1)
            width = a.shape[1] if a.ndim == 2 else 1
            args.append(flat[r * width : r * width + nr * nc].reshape((nr, nc), order="F"))
        res = np.asarray(self.fn(*args), dtype=float).reshape(-1, order="F")
        flat = self.out.reshape(-1)
        width = self.out.shape[1] if self.out.ndim == 2 else 1
        flat[out_row * width : out_row * width + res.size] = res


class VirtualMachine(Backend):
    """CasADi's virtual machine: the functions of pvtol/contract/rk4.py built from generated/ in-process."""

    name = "casadi-vm"

    def __init__(self, gen):
        self.gen = gen
        self._fns = {}

    def functions(self, controller, matched: bool = False) -> dict:
        """The RK4 functions of the controller's split loop (or, ``matched``, of its loop designed on the plant)."""
        key = (controller, matched if matched == SAMPLED else bool(matched))
        if key not in self._fns:
            sim = self.gen.design["simulation"]
            if matched == SAMPLED:
                parts = sampled_parts(self.gen, controller)
                names = sampled.state_names(
                    self.gen.controller(controller)["state_names"][: parts.n_plant], parts.entry
                )
                self._fns[key] = sampled.functions(
                    parts, tag(self.gen, controller), names, sim["position_bound"], sim["rate_bound"]
                )
                return self._fns[key]
            cl = self.gen.load(function_name(self.gen, controller, matched))
            names = self.gen.controller(controller)["state_names"]
            self._fns[key] = rk4.functions(
                cl, tag(self.gen, controller, matched), names, sim["position_bound"], sim["rate_bound"]
            )
        return self._fns[key]

    def evaluator(self, controller, role, matched=False):
        return _VMEvaluator(self.functions(controller, matched)[role])


def sampled_parts(gen, controller) -> sampled.Parts:
    """The generated pieces of the sampled loop of ``controller`` (pvtol/contract/sampled.py)."""
    info = gen.controller(controller)
    entry = info["sampled"]
    n_plant = gen.plant_states(controller)
    reads = entry["reads"]
    if list(info["state_names"][: len(reads)]) != list(reads):
        raise AssertionError(f"the sampled law of {controller} reads {reads}, not the first plant states")
    return sampled.Parts(
        gen.load("plant_ode"),
        gen.load(entry["law_function"]),
        gen.load(entry["integrands_function"]),
        entry,
        n_plant,
        len(info["gain_names"]),
        gen.load(entry["applied_function"]) if entry["applied_function"] else None,
    )
