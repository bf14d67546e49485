"""autopilot.kernel_views.matrix: the 2-D view of a block that numba's reshape would make
(same values, shape, strides, memory and owner)."""

from __future__ import annotations

import sys

import numpy as np
from numba import njit

from autopilot.kernel_views import matrix


@njit(cache=True)
def _both(flat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return matrix(flat[4:16], 3, 4), flat[4:16].reshape((3, 4))


@njit(cache=True)
def _write(flat: np.ndarray) -> None:
    matrix(flat[4:16], 3, 4)[1, 2] = -1.0


def test_matrix_is_the_reshaped_view_of_the_same_memory() -> None:
    flat = np.arange(20.0)
    view, reshaped = _both(flat)
    assert view.shape == reshaped.shape == (3, 4)
    assert view.strides == reshaped.strides and view.flags.c_contiguous
    assert view.tobytes() == reshaped.tobytes()
    _write(flat)
    assert flat[4 + 1 * 4 + 2] == -1.0 and view[1, 2] == -1.0  # a view, not a copy


def test_matrix_keeps_its_owner_alive() -> None:
    flat = np.arange(20.0)
    before = sys.getrefcount(flat)
    view, reshaped = _both(flat)
    assert sys.getrefcount(flat) > before
    del view, reshaped
    assert sys.getrefcount(flat) == before
