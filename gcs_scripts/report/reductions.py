"""Sums over the rows or the columns of a narrow (N, m) float64 array, as numpy adds them.

``np.sum(a, axis=0)`` of an (N, 3) array adds the rows one after the other (not pairwise: the
reduced axis is not the inner one), but walks them with an inner loop of m = 3 elements, ~60000
times for a minute of 1 kHz samples (~1 ms each); ``np.sum(a, axis=1)`` the same, one short sum
per row. The report takes a dozen such sums of every flight. These kernels add the same numbers
in the same order from the same start (0.0), so they give the same bits in a few per cent of the
time (tests/test_report_metrics.py compares them with numpy on random arrays).
"""

from __future__ import annotations

import numpy as np
from numba import njit

_SIGNATURES = ["float64[::1](float64[:, ::1])", "float64[::1](float64[:, :])"]


@njit(_SIGNATURES, cache=True)
def _column_sums(a: np.ndarray) -> np.ndarray:
    out = np.zeros(a.shape[1])
    for i in range(a.shape[0]):
        for j in range(a.shape[1]):
            out[j] += a[i, j]
    return out


@njit(_SIGNATURES, cache=True)
def _row_sums(a: np.ndarray) -> np.ndarray:
    out = np.zeros(a.shape[0])
    for i in range(a.shape[0]):
        total = 0.0
        for j in range(a.shape[1]):
            total += a[i, j]
        out[i] = total
    return out


def _rows_outer(a: np.ndarray, widths: range) -> bool:
    """Whether numpy adds ``a``'s rows one by one: a 2-D float64 array, some rows, a width
    in ``widths``, and its rows the outer axis in memory (else numpy's loop runs along the
    columns, pairwise, and only its own sum gives its bits)."""
    return (a.ndim == 2 and a.dtype == np.float64 and a.shape[0] > 0
            and a.shape[1] in widths and abs(a.strides[0]) > abs(a.strides[1]))


#: Widths added row after row: numpy's sum along axis 0 for two columns and more; along
#: axis 1, its pairwise sum is a plain loop below eight elements.
_COLUMNS, _ROWS = range(2, 1 << 30), range(1, 8)


def column_sums(a: np.ndarray) -> np.ndarray:
    """``np.sum(a, axis=0)``, bit for bit."""
    a = np.asarray(a)
    return _column_sums(a) if _rows_outer(a, _COLUMNS) else np.sum(a, axis=0)


def column_means(a: np.ndarray) -> np.ndarray:
    """``np.mean(a, axis=0)``, bit for bit (numpy's mean: the sum divided by the count)."""
    a = np.asarray(a)
    return _column_sums(a) / a.shape[0] if _rows_outer(a, _COLUMNS) else np.mean(a, axis=0)


def row_sums(a: np.ndarray) -> np.ndarray:
    """``np.sum(a, axis=1)``, bit for bit."""
    a = np.asarray(a)
    return _row_sums(a) if _rows_outer(a, _ROWS) else np.sum(a, axis=1)
