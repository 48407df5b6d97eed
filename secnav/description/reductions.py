"""Row reductions and tests over the small arrays of the batch modules, bit for bit as NumPy's own.

The kinematic world (:mod:`secnav.kinematic`) works on (trials, few) arrays: a thousand rows of 3 to 8 landmarks.
NumPy's reductions over such short rows pay a large per-row overhead; these give the same numbers by a few column
operations instead. Each states the order NumPy adds in, which ``tests/test_kinematic.py`` checks against NumPy
itself (signed zeros included): a sum in another order would change the last bits, and with them the committed
results.
"""

from __future__ import annotations

import numpy as np

__all__ = ["clip", "col_sum", "hypot_exceeds", "row_sum"]

# ``clip(a, lo, hi)``: the ufunc that ``np.clip`` of a float array with both bounds ends in, called directly, without
# np.clip's two Python wrappers (~2 µs a call; a batch makes a hundred thousand calls): the same function, so the
# same numbers (tests/test_kinematic.py checks). Another NumPy layout falls back to np.clip itself.
try:
    from numpy._core.umath import clip
except ImportError:  # pragma: no cover
    clip = np.clip


def row_sum(a: np.ndarray) -> np.ndarray:
    """``a.sum(axis=1)`` of a (B, n) float array, bit for bit, faster for the few columns of a batch of fixes.

    For n < 8 NumPy adds a row's entries one after the other from 0 (``((0 + a0) + a1) + ...``, whatever B, the
    -0 of an all -0 row becoming 0), which n − 1 column additions give without the per-row overhead of the
    reduction; from 8 on it sums pairwise, and the reduction itself is used.
    """
    n = a.shape[1]
    if not 0 < n < 8:
        return a.sum(axis=1)
    out = a[:, 0] + 0.0
    for j in range(1, n):
        out += a[:, j]
    return out


def col_sum(a: np.ndarray) -> np.ndarray:
    """Each row's entries of a (B, n) array added one after the other from 0, ``((0 + a0) + a1) + ...``.

    The order in which NumPy reduces over an axis that is not the contiguous last one (``x.sum(axis=1)`` of a
    (B, n, 2) array) and in which ``np.einsum`` sums products over a non-contiguous axis (``"bni,bnj->bij"``,
    ``"bn,bn->b"`` of strided views): so ``col_sum(a * b)`` is such an einsum bit for bit, by column additions
    that skip its per-row overhead (``tests/test_kinematic.py`` checks both).
    """
    out = a[:, 0] + 0.0
    for j in range(1, a.shape[1]):
        out += a[:, j]
    return out


def hypot_exceeds(x: np.ndarray, y: np.ndarray, length: float | np.ndarray) -> np.ndarray:
    """``np.hypot(x, y) > length``, with hypot (a slow function) evaluated only where the larger of |x| and |y|
    leaves the answer open: hypot is at least it and at most √2 times it, so a larger half-axis beyond ``length``
    (with 2⁻⁴⁰ to spare for hypot's last bit) answers yes and one below ``length / 1.5`` answers no."""
    if len(x) < 256:  # for a few values the bound costs more than it saves
        return np.hypot(x, y) > length
    big = np.maximum(np.abs(x), np.abs(y))
    out = big > length * (1.0 + 2.0**-40)
    open_ = np.nonzero(~out & (big * 1.5 > length))[0]
    if len(open_):
        out[open_] = np.hypot(x[open_], y[open_]) > np.broadcast_to(length, np.shape(x))[open_]
    return out
