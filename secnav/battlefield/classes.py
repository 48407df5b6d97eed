"""Stage 4, classes: which landmark class each placed landmark gets, so a detection's class names it."""

from __future__ import annotations

import numpy as np

from secnav.battlefield.layout import Layout, LayoutRejectedError
from secnav.battlefield.params import BattlefieldParams
from secnav.description.catalog import LANDMARK_CLASSES

_SEARCH_BUDGET = 100_000  # backtracking steps before the layout is dropped


def assign_classes(rng: np.random.Generator, lay: Layout, p: BattlefieldParams) -> list[str]:
    """Classes for the landmarks: unique within a cluster, two of one class at least
    ``same_class_min_separation_m`` apart, each class used ``class_uses`` times (DSATUR backtracking)."""
    assert lay.lm_xy is not None and lay.lm_cluster is not None
    n = len(lay.lm_xy)
    n_cls = len(LANDMARK_CLASSES)
    lo_use, hi_use = p.class_uses
    d = np.hypot(*(lay.lm_xy[:, None] - lay.lm_xy[None]).transpose(2, 0, 1))
    conflict = (d < p.same_class_min_separation_m) | (lay.lm_cluster[:, None] == lay.lm_cluster[None, :])
    np.fill_diagonal(conflict, False)
    nbrs = [np.nonzero(conflict[i])[0] for i in range(n)]
    colour = -np.ones(n, dtype=int)
    uses = np.zeros(n_cls, dtype=int)
    pref = [rng.permutation(n_cls) for _ in range(n)]
    budget = [_SEARCH_BUDGET]

    def solve(left: int) -> bool:
        budget[0] -= 1
        if left == 0:
            return True
        if budget[0] < 0 or np.maximum(lo_use - uses, 0).sum() > left:
            return False
        best, best_opts = -1, None
        for i in range(n):  # DSATUR: the uncoloured landmark with the fewest allowed classes
            if colour[i] >= 0:
                continue
            taken = set(colour[nbrs[i]].tolist())
            opts = [int(c) for c in pref[i] if c not in taken and uses[c] < hi_use]
            if best_opts is None or len(opts) < len(best_opts):
                best, best_opts = i, opts
                if not opts:
                    return False
        assert best_opts is not None
        for c in sorted(best_opts, key=lambda c: uses[c]):  # least-used classes first
            colour[best] = c
            uses[c] += 1
            if solve(left - 1):
                return True
            colour[best] = -1
            uses[c] -= 1
        return False

    if not solve(n):
        raise LayoutRejectedError("classes")
    return [LANDMARK_CLASSES[c] for c in colour]
