"""Evaluation paths of the closed loop: the CasADi virtual machine (and compiled C, see compiled.py)."""

from __future__ import annotations

import numpy as np

from . import integrators
from .controllers import function_name


class Backend:
    """Evaluates RK4 trajectories and closed-loop outputs of generated closed loops."""

    name = "abstract"

    def trajectory(self, controller, n_steps, xa0, t, d, p, k, dt) -> np.ndarray:
        raise NotImplementedError

    def outputs(self, controller, X, t, d, p, k) -> np.ndarray:
        raise NotImplementedError


class VirtualMachine(Backend):
    """CasADi's virtual machine: SX functions built from generated/, evaluated in-process."""

    name = "casadi-vm"

    def __init__(self, gen):
        self.gen = gen
        self._steps = {}
        self._horizons = {}
        self._maps = {}

    def step(self, controller):
        if controller not in self._steps:
            cl = self.gen.load(function_name(controller))
            self._steps[controller] = integrators.rk4_step(cl, f"rk4_step_{controller.replace('-', '_')}")
        return self._steps[controller]

    def horizon(self, controller, n_steps):
        key = (controller, n_steps)
        if key not in self._horizons:
            self._horizons[key] = integrators.horizon(self.step(controller), n_steps)
        return self._horizons[key]

    def trajectory(self, controller, n_steps, xa0, t, d, p, k, dt):
        H = self.horizon(controller, n_steps)
        X = H(xa0, np.asarray(t, dtype=float)[None, :], np.asarray(d, dtype=float).T, p, k, dt)
        return np.array(X).T

    def outputs(self, controller, X, t, d, p, k):
        m = X.shape[0]
        key = (controller, m)
        if key not in self._maps:
            self._maps[key] = self.gen.load(function_name(controller)).map(m)
        out = self._maps[key](x=X.T, t=np.asarray(t)[None, :], d=np.asarray(d).T, p=p, k=k)
        return np.array(out["y"]).T


def default_backend(gen) -> Backend:
    return VirtualMachine(gen)
