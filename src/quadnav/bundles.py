"""Constant and scratch bundles handed to compiled code as one structured NumPy record.

A tuple of arrays passed to a compiled function costs two atomic reference-count operations
per array and call: Numba counts every array argument up on entry and down at each exit, and
where a function branches, LLVM's merging of the exits defeats Numba's pass that removes the
pairs (llvmlite issue 1044). A function taking the paper UKF's constants and work space, 24
arrays, with one ``if`` in it took 195 ns per call for that alone (measured here, 1 ns without
the branch). A record's array fields have no reference count: the record is passed as one
pointer and its fields are views into it. So the bundles the estimator's hot path passes
around (:class:`~quadnav.navigation.paper_ukf.UKFConsts`,
:class:`~quadnav.navigation.paper_ukf.UKFWorkspace`) are records.

Compiled code reads a record's array field as a fixed-shape view (Numba's ``NestedArray``);
passing ``rec.field[:]`` on to a callee gives it a plain array, so a callee is compiled once
for plain and record-held arrays alike. Python reads the fields as attributes too
(``numpy.record``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


def _field(name: str, value) -> tuple:
    if isinstance(value, np.ndarray):
        # Numba has no record field of bools: a bool array is held as uint8, and compiled code
        # reads it back with ``rec.field[:].view(np.bool_)``.
        dtype = np.uint8 if value.dtype == np.bool_ else value.dtype
        return (name, dtype, value.shape)
    if isinstance(value, (bool, np.bool_)):
        return (name, np.bool_)
    if isinstance(value, (int, np.integer)):
        return (name, np.int64)
    if isinstance(value, (float, np.floating)):
        return (name, np.float64)
    kind = type(value).__name__
    raise TypeError(f"as_record: field {name!r} is a {kind}, not an array or number")


def as_record(bundle: NamedTuple) -> np.record:
    """``bundle``'s fields copied into one aligned structured record: arrays keep their shape
    and dtype (bool arrays become uint8), and bools, ints and floats become ``bool``, ``int64``
    and ``float64``."""
    fields = [_field(name, value) for name, value in zip(bundle._fields, bundle, strict=True)]
    store = np.zeros(1, dtype=np.dtype(fields, align=True)).view(np.recarray)
    for name, value in zip(bundle._fields, bundle, strict=True):
        store[name][0] = value
    return store[0]
