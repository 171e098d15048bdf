"""Parameter distributions of a robust Monte Carlo: each run draws its plant from them.

A distribution is ``("uniform", lo, hi)`` or ``("normal", mean, std)`` (a tuple
or a list; on the command line ``uniform:LO:HI``, ``normal:MEAN:STD``):

``uniform``
    uniform on [lo, hi); lo < hi, and lo must be a physical value of the
    parameter (``pvtol.contract.assumptions.physical_error``: a mass > 0, say), so
    every draw is.
``normal``
    a normal of ``mean`` and ``std`` > 0 truncated to
    mean +- ``TRUNCATION`` std (drawn by inversion of its CDF); the lower end
    mean - TRUNCATION std must be physical. A normal whose truncated
    support reaches non-physical values is rejected up front (not truncated
    further), so no run is drawn from a distribution other than the one named,
    and no run has a non-physical plant.

Run ``i`` of a batch with seed ``S`` draws its parameters from
``numpy.random.SeedSequence(S, spawn_key=(i, 1))``, apart from its wind
(``spawn_key=(i,)``, unchanged): the first 53 bits of word ``j`` of its
``generate_state(n_p, numpy.uint64)`` are the uniform number of parameter
``j`` (in ``parameter_names`` order), whether or not the others are drawn. So
each run's plant depends on (S, i) alone, whatever the chunking or threads.
With a compiled backend these words are made in C (generated/wind.c,
``pvtol_stream_uniforms``: numpy's SeedSequence, bit for bit), else by numpy.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np
from scipy.special import ndtr, ndtri

from ..contract.assumptions import physical_error
from ..contract.errors import InputError

#: a normal distribution is truncated to mean +- TRUNCATION std
TRUNCATION = 3.0
#: the distributions and what their two numbers are
KINDS = {"uniform": ("lo", "hi"), "normal": ("mean", "std")}
#: the spawn key of run i's parameter stream is (i, STREAM); the wind's is (i,)
STREAM = 1


@dataclass(frozen=True)
class Distribution:
    """One parameter's distribution (see the module docstring).

    Attributes
    ----------
    name : str
        The parameter it is for.
    kind : {'uniform', 'normal'}
    a, b : float
        lo, hi (uniform) or mean, std (normal).
    """

    name: str
    kind: str
    a: float
    b: float

    @property
    def support(self) -> tuple:
        """The interval the draws lie in: [lo, hi) or mean +- TRUNCATION std."""
        if self.kind == "uniform":
            return self.a, self.b
        return self.a - TRUNCATION * self.b, self.a + TRUNCATION * self.b

    def draw(self, u: np.ndarray) -> np.ndarray:
        """The values of uniform numbers ``u`` in [0, 1) (inversion of the CDF).

        Parameters
        ----------
        u : ndarray
            Uniform numbers in [0, 1).

        Returns
        -------
        ndarray
            Values in ``support``.
        """
        u = np.asarray(u, dtype=float)
        if self.kind == "uniform":
            return np.minimum(self.a + (self.b - self.a) * u, np.nextafter(self.b, self.a))
        lo, hi = ndtr(-TRUNCATION), ndtr(TRUNCATION)
        x = self.a + self.b * ndtri(lo + (hi - lo) * u)
        return np.clip(x, *self.support)

    def __str__(self) -> str:
        return f"{self.kind}:{self.a!r}:{self.b!r}"


def parse(name: str, spec) -> Distribution:
    """A checked distribution of parameter ``name`` from a tuple, list or CLI text.

    Parameters
    ----------
    name : str
        The parameter (for messages and the physical check).
    spec : tuple, list or str
        ``("uniform", lo, hi)``, ``("normal", mean, std)``, or ``"uniform:lo:hi"``, ``"normal:mean:std"``.

    Returns
    -------
    Distribution

    Raises
    ------
    ValueError
        Naming the parameter and the distribution: an unknown kind (the message lists
        the allowed), not two finite numbers, lo >= hi, std <= 0, or a support that
        reaches non-physical values.
    """
    allowed = ", ".join(f"{k}:{a.upper()}:{b.upper()}" for k, (a, b) in KINDS.items())
    if isinstance(spec, str):
        parts = spec.split(":")
    elif isinstance(spec, (tuple, list)):
        parts = list(spec)
    else:
        raise InputError(f"parameter {name} = {spec!r}: not a number or a distribution; allowed: a number, {allowed}")
    where = f"parameter {name} = {spec!r}"
    if len(parts) != 3 or not isinstance(parts[0], str):
        raise InputError(f"{where}: expected a distribution KIND and two numbers; allowed: {allowed}")
    kind = parts[0].strip().lower()
    if kind not in KINDS:
        raise InputError(f"{where}: unknown distribution {parts[0]!r}; allowed: {allowed}")
    values = []
    for label, text in zip(KINDS[kind], parts[1:]):
        if isinstance(spec, str):  # text numbers only in text (a tuple's "0.2" is not a number, as elsewhere)
            try:
                v = float(text)
            except ValueError:
                raise InputError(f"{where}: {kind} {label} = {text!r} is not a number") from None
        elif isinstance(text, numbers.Real) and not isinstance(text, (bool, np.bool_)):
            v = float(text)
        else:
            raise InputError(f"{where}: {kind} {label} = {text!r} is not a number")
        if not math.isfinite(v):
            raise InputError(f"{where}: {kind} {label} = {v!r} is not finite")
        values.append(v)
    a, b = values
    if kind == "uniform" and not a < b:
        raise InputError(f"{where}: uniform needs lo < hi, got lo = {a!r}, hi = {b!r}")
    if kind == "normal" and not b > 0:
        raise InputError(f"{where}: normal needs std > 0, got std = {b!r}")
    dist = Distribution(name, kind, a, b)
    lo = dist.support[0]  # every physical rule is a lower bound (> 0 or >= 0)
    why = physical_error(name, lo)
    if why:
        what = (
            "its lower bound lo"
            if kind == "uniform"
            else f"mean - {TRUNCATION:g} std (normals are truncated to mean +- {TRUNCATION:g} std)"
        )
        raise InputError(f"{where}: draws would not be physical: {what} = {lo!r}; {why}")
    return dist


def split(parameters, names) -> tuple:
    """The numbers and the distributions of a ``parameters`` dict of ``montecarlo``.

    Parameters
    ----------
    parameters : dict, sequence or None
        {name: number or distribution}, or what ``pvtol.simulate`` takes.
    names : list of str
        ``parameter_names``: the names a distribution may be for.

    Returns
    -------
    tuple
        (fixed, distributions): ``parameters`` without the distributions (None,
        a dict or the sequence as given) and {name: Distribution}.
    """
    if not isinstance(parameters, dict):
        return parameters, {}
    fixed, dists = {}, {}
    for key, value in parameters.items():
        if isinstance(value, (str, tuple, list)):
            if key not in names:
                raise InputError(f"unknown parameter {key!r}; allowed: {', '.join(names)}")
            dists[key] = parse(key, value)
        else:
            fixed[key] = value
    return fixed, dists


def stream_uniforms(seed: int, runs, n_words: int) -> np.ndarray:
    """(len(runs), n_words): the uniform numbers of the runs' parameter streams, by numpy (the definition).

    Row r holds the first 53 bits, as a double in [0, 1), of each uint64 word of
    ``SeedSequence(seed, spawn_key=(runs[r], STREAM)).generate_state(n_words, numpy.uint64)``.
    """
    words = np.stack(
        [np.random.SeedSequence(seed, spawn_key=(i, STREAM)).generate_state(n_words, np.uint64) for i in runs]
    )
    return (words >> np.uint64(11)).astype(float) * 2.0**-53


def draw_parameters(names, p, dists: dict, seed: int, runs, backend=None) -> np.ndarray:
    """Each run's plant parameters: ``p`` with the distributed entries drawn from the run's own stream.

    Parameters
    ----------
    names : list of str
        ``parameter_names`` (the order of ``p``).
    p : ndarray (n_p,)
        The fixed values (every entry not in ``dists``).
    dists : dict of str to Distribution
    seed : int
        Seed of the batch.
    runs : range or sequence of int
        The run indices.
    backend : pvtol.engines.backend.Backend, optional
        With a compiled backend, the streams of a range of runs are drawn in C
        (``stream_uniforms`` of generated/wind.c, well under a microsecond a run
        instead of about 15 under the GIL), the same bits as numpy's
        (tests/test_seeds.py); otherwise by numpy.

    Returns
    -------
    ndarray (len(runs), n_p)
    """
    runs = runs if isinstance(runs, range) else list(runs)
    out = np.tile(np.asarray(p, dtype=float), (len(runs), 1))
    if not dists or not runs:
        return out
    in_c = getattr(backend, "stream_uniforms", None)
    if in_c is not None and isinstance(runs, range) and runs.step == 1:
        u = in_c(seed, runs.start, len(runs), STREAM, len(names))
    else:
        u = stream_uniforms(seed, runs, len(names))
    for key, dist in dists.items():
        j = names.index(key)
        out[:, j] = dist.draw(u[:, j])
    return out
