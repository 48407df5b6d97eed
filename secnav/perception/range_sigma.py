"""Per-class factors on the stereo part of the reported range sigma, fitted on rendered views of a map the
closed loop is not judged on.

``stereo.landmark_range`` reports ``sigma = hypot(k_c · Z² σ_d / (f B), σ_offset)``: ``σ_d`` is one box-level
disparity sigma for every class (``benchmarks/stereo.py --calibrate``, a robust spread over far views of lone
landmarks with ground-truth boxes), ``k_c`` this module's factor for class ``c``. With ``k = 1`` the error in
units of the reported sigma had an RMS of 2.1-2.2 for the mast on two maps (its lattice shows the ground through
it and SGBM's window mixes the two), 1.3-1.5 for the water tower and the hangar and 1.2 for the tower, so every
test that reads the sigma (trilateration's weights, RAIM, the EKF's gate, the landmark monitor) over-trusted
those classes; on the battlefield the mast was the first landmark the monitor falsely declared moved in 11 of
17 clean rendered runs (docs/integrity.md).

:func:`fit_factor` finds, per class, the ``k`` that makes the RMS of error / sigma 1 on the fitting views, and
never less than 1 (a class whose sigma is already pessimistic keeps it: the factor is no licence to trust a
class more than the calibration does). ``benchmarks/range_sigma.py`` renders the views, fits and writes
``sim/assets/range_sigma.json``; :func:`load_range_sigma` reads it.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np


def fit_factor(errors: np.ndarray, stereo_sigma: np.ndarray, offset_sigma: np.ndarray) -> float:
    """The ``k >= 1`` with ``RMS(error / hypot(k · stereo, offset)) = 1`` (1 when that holds already at k = 1).

    ``errors``: range errors (m); ``stereo_sigma``: the disparity part of each one's sigma at ``k = 1``;
    ``offset_sigma``: the rest (the axis offset's spread). The RMS falls as ``k`` grows, so the root is
    bracketed and found by bisection to 1e-9 relative.
    """
    e, s, o = (np.asarray(a, dtype=float) for a in (errors, stereo_sigma, offset_sigma))
    if not (e.shape == s.shape == o.shape and e.ndim == 1 and len(e) > 0):
        raise ValueError(
            f"fit_factor needs three equal 1-D arrays with one element or more, got {e.shape}, {s.shape}, {o.shape}"
        )
    if not (np.isfinite(e).all() and (s > 0).all() and np.isfinite(s).all() and (o >= 0).all()):
        raise ValueError("fit_factor needs finite errors, stereo sigmas > 0 and offset sigmas >= 0")

    def rms(k: float) -> float:
        return float(np.sqrt(np.mean((e / np.hypot(k * s, o)) ** 2)))

    if rms(1.0) <= 1.0:
        return 1.0
    lo, hi = 1.0, 2.0
    while rms(hi) > 1.0:
        lo, hi = hi, 2.0 * hi
    while hi - lo > 1e-9 * hi:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if rms(mid) > 1.0 else (lo, mid)
    return 0.5 * (lo + hi)


def load_range_sigma(
    path: str | Path, resolution: tuple[int, int] | None = None, classes: Mapping | None = None
) -> dict[str, float]:
    """The factors of ``path`` (``range_sigma.json``) for ``resolution`` (the fit at that size, else the one with
    the closest height, as the stereo parameters are picked; None: the first), by class. A missing file gives
    no factors (every class 1). ``classes``: the known classes (a factor for another is an error). ValueError
    naming the file and the field for anything else."""
    path = Path(path)
    if not path.exists():
        return {}
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not JSON ({exc})") from exc
    fits = data.get("fits") if isinstance(data, dict) else None
    if not isinstance(fits, list) or not fits:
        raise ValueError(f"{path}: 'fits' must be a non-empty list")
    for i, f in enumerate(fits):
        res = f.get("resolution") if isinstance(f, dict) else None
        if not (isinstance(res, list) and len(res) == 2 and all(isinstance(v, int) and v > 0 for v in res)):
            raise ValueError(f"{path}: fits[{i}].resolution must be [width, height] in pixels, got {res!r}")
        if not isinstance(f.get("classes"), dict):
            raise ValueError(f"{path}: fits[{i}].classes must be an object of class: {{factor, ...}}")
    if resolution is None:
        fit = fits[0]
    else:
        exact = [f for f in fits if tuple(f["resolution"]) == tuple(resolution)]
        fit = exact[0] if exact else min(fits, key=lambda f: abs(f["resolution"][1] - resolution[1]))
    i = fits.index(fit)
    out: dict[str, float] = {}
    for cls, entry in fit["classes"].items():
        where = f"{path}: fits[{i}].classes.{cls}.factor"
        if classes is not None and cls not in classes:
            raise ValueError(f"{path}: fits[{i}].classes has unknown class {cls!r}; known: {sorted(classes)}")
        k = entry.get("factor") if isinstance(entry, dict) else None
        if isinstance(k, bool) or not isinstance(k, int | float) or not (math.isfinite(k) and 1.0 <= k <= 100.0):
            raise ValueError(f"{where} must be a number in [1, 100], got {k!r}")
        out[cls] = float(k)
    return out
