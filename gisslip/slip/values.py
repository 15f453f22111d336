"""Equality by value for the small classes of :mod:`gisslip.slip` that hold arrays.

A dataclass's generated ``__eq__`` compares its fields as a tuple, which asks numpy for the
truth value of an element-wise array comparison and raises. :class:`ArrayValue` compares
field by field instead: arrays by shape and contents (NaN equal to NaN), containers item by
item, anything else with ``==``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = ["ArrayValue", "values_equal", "tuples_equal"]


def _arrays_equal(a: np.ndarray, b: np.ndarray) -> bool:
    if a.shape != b.shape:
        return False
    inexact = np.issubdtype(a.dtype, np.inexact) and np.issubdtype(b.dtype, np.inexact)
    return bool(np.array_equal(a, b, equal_nan=inexact))


def values_equal(a: Any, b: Any) -> bool:
    """Whether two values are equal, comparing arrays and containers of arrays by contents.

    Examples
    --------
    >>> values_equal({"x": np.array([1.0, np.nan])}, {"x": np.array([1.0, np.nan])})
    True
    >>> values_equal((np.zeros(2),), (np.zeros(3),))
    False
    """
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        if not (isinstance(a, np.ndarray) and isinstance(b, np.ndarray)):
            return False
        return _arrays_equal(a, b)
    if isinstance(a, Mapping) and isinstance(b, Mapping):
        return a.keys() == b.keys() and all(values_equal(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return type(a) is type(b) and len(a) == len(b) and all(
            values_equal(x, y) for x, y in zip(a, b, strict=True))
    if a is b:
        return True
    return bool(a == b)


def tuples_equal(a: tuple, b: object) -> bool:
    """``==`` of two named tuples of the same type holding arrays (their ``__eq__``)."""
    return type(b) is type(a) and values_equal(tuple(a), tuple(b))


class ArrayValue:
    """Mixin for a dataclass declared with ``eq=False``: ``==`` compares the fields by value.

    Such values are unhashable (their arrays are), as they were with the generated ``__eq__``.
    """

    __hash__ = None  # type: ignore[assignment]  # arrays are unhashable: so is the value

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        return all(values_equal(getattr(self, f.name), getattr(other, f.name))
                   for f in dataclasses.fields(self) if f.compare)  # type: ignore[arg-type]
