"""Bundles as records (quadnav.bundles): what goes in comes out, in Python and compiled code."""

import pickle
from typing import NamedTuple

import numpy as np
import pytest
from numba import njit

from quadnav.bundles import as_record
from quadnav.navigation.paper_ukf import EstimatorParams, UKFConsts, UKFWorkspace, make_workspace


class _Bundle(NamedTuple):
    matrix: np.ndarray
    mask: np.ndarray
    count: int
    scale: float
    on: bool


def _bundle() -> _Bundle:
    return _Bundle(np.arange(6.0).reshape(2, 3), np.array([True, False, True]), 3, 0.5, True)


def test_every_field_comes_back_with_its_value_and_shape():
    b = _bundle()
    r = as_record(b)
    assert r.matrix.shape == (2, 3) and r.matrix.dtype == np.float64
    np.testing.assert_array_equal(r.matrix, b.matrix)
    assert r.mask.dtype == np.uint8  # Numba has no record field of bools
    np.testing.assert_array_equal(r.mask.astype(bool), b.mask)
    assert r.count == 3 and isinstance(r.count, np.int64)
    assert r.scale == 0.5 and isinstance(r.scale, np.float64)
    assert r.on is np.True_


def test_the_record_owns_a_copy():
    b = _bundle()
    r = as_record(b)
    b.matrix[0, 0] = 99.0
    assert r.matrix[0, 0] == 0.0


@njit(cache=False)
def _use(r):
    """Reads the fields as compiled code does and writes through a view."""
    m = r.matrix[:]
    total = 0.0
    for i in range(m.shape[0]):
        for j in range(m.shape[1]):
            total += m[i, j]
    mask = r.mask[:].view(np.bool_)
    m[1, 2] = total * r.scale if mask[2] and r.on else -1.0
    return total + r.count


def test_compiled_code_reads_the_fields_and_writes_into_the_record():
    r = as_record(_bundle())
    assert _use(r) == 15.0 + 3
    assert r.matrix[1, 2] == 7.5


def test_a_record_survives_pickling():
    r = as_record(_bundle())
    back = pickle.loads(pickle.dumps(r))
    assert back.dtype == r.dtype
    np.testing.assert_array_equal(back.matrix, r.matrix)
    assert back.count == r.count


def test_a_field_that_is_neither_array_nor_number_is_refused():
    class Named(NamedTuple):
        name: str

    with pytest.raises(TypeError, match="'name' is a str"):
        as_record(Named("x"))


def test_the_paper_ukf_bundles_hold_the_documented_fields():
    uc = EstimatorParams().consts()
    ws = make_workspace()
    assert uc.dtype.names == UKFConsts._fields
    assert ws.dtype.names == UKFWorkspace._fields
    assert uc.wm.shape == (2 * uc.n + 1,) and ws.chi.shape == (2 * uc.n + 1, uc.n)
    assert abs(uc.wm.sum() - 1.0) < 1e-12
    assert uc.angle_mask.astype(bool).tolist() == [j == 5 for j in range(15)]
