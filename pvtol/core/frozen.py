"""A read-only dict: the mapping fields of the option objects (``Implementation``, ``Scenario``), hashable."""

from __future__ import annotations


class FrozenDict(dict):
    """A dict that refuses every change after it is made, hashable by its items.

    It stays a ``dict`` (``json.dumps``, ``==`` with a plain dict, ``**`` unpacking), and it pickles
    (the option objects cross process boundaries in sweeps).
    """

    def _refuse(self, *args, **kwargs):
        raise TypeError("this mapping is read-only: make a changed copy (e.g. Implementation.replace)")

    __setitem__ = __delitem__ = __ior__ = _refuse
    clear = pop = popitem = setdefault = update = _refuse

    def __hash__(self) -> int:  # type: ignore[override]  # dict is unhashable; a frozen one is
        return hash(tuple(self.items()))

    def __reduce__(self):
        return (type(self), (dict(self),))

    def __copy__(self):
        return self

    def __deepcopy__(self, memo):
        return self
