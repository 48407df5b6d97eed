"""2-D resection: the rover's pose (x, y, heading) from ranges AND bearings to landmarks at known positions.

Trilateration (:mod:`secnav.perception.trilateration`) uses the ranges only and gets the heading afterwards.
The bearings are about ten times more precise than the ranges along the ray's normal (0.1-0.3° against 1-3 % of
the range, docs/perception.md), so solving for the pose from both at once pins down the direction that ranges
to a few landmarks ahead leave weak, and it needs no spread of the landmarks: collinear landmarks are ambiguous
for ranges (mirror image) but not for bearings.

Model, for a landmark at ``l`` seen from the pose ``(x, y, θ)``, ``d = l − p``:

- range ``‖d‖`` with standard deviation ``σ_r`` (the stereo measurement's own);
- bearing ``atan2(d_y, d_x) − θ`` (counter-clockwise from the body's +x), standard deviation ``σ_b``
  (:data:`DEFAULT_BEARING_SIGMA_RAD` unless given per measurement; ``None`` leaves the bearing out, e.g. a box
  cut by the image border, whose bearing is biased).

The steps of :func:`resect`:

1. each landmark id once (the smallest ``σ_r`` kept, as trilateration does), at least ``min_landmarks``;
2. ``scipy.optimize.least_squares`` (trust-region reflective, the analytic Jacobian of :func:`residuals`) on the
   normalised residuals ``(predicted − measured)/σ``, started from the given pose (the identification's rigid
   layout fit) with the position inside the map bounds;
3. **consistency**: ``χ² = Σ residual²`` against ``scipy.stats.chi2(m − 3)`` (``m`` measurements) at
   ``alpha``. If it fails and there are at least 4 landmarks, each landmark is left out in turn and the subset
   with the smallest χ² is kept if it passes its own test (``excluded`` names the landmark). With 3 landmarks
   (``m − 3`` = 3) the test still detects a gross error but cannot say which landmark carries it: a
   :class:`~secnav.perception.trilateration.NoFix`, code ``"inconsistent"``.
   Leave-one-out is chosen over a robust loss (soft-L1, Huber) because the faults that matter here are a
   misidentified landmark or a range gone wrong, one at a time, with 3-8 landmarks: trying the n subsets is
   exact for one fault and cheap (n small solves), whereas a robust loss needs a scale and still leaks part of
   a gross error into the pose, and a χ² check is needed afterwards anyway. A misidentified landmark corrupts
   its range and bearing together, so a landmark is left out whole;
4. **covariance**: ``(Jᵀ J)⁻¹`` of the normalised residuals at the solution, the 3x3 Cramér-Rao bound of
   (x, y, θ); unscaled, for the same reason as trilateration's (the σ are modelled, the χ² reported apart).

The result, :class:`ResectionFix`, is a :class:`~secnav.perception.trilateration.Fix` (position, 2x2 covariance:
what the navigator and the estimators read) that also carries the heading, its sigma and the 3x3 covariance.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares
from scipy.special import chdtri  # the χ² inverse survival function, without importing scipy.stats

from secnav.perception.trilateration import Bounds, Fix, NoFix, RangeMeasurement, one_per_landmark

# Measured bearing noise of the stereo pipeline: sim/assets/sensor_model.json's bearing_sigma_rad, fitted by
# `secnav calibrate-sensor` on rendered views, is 0.0049 rad (0.28°) for 20-40 m and 0.0028 rad (0.16°) for
# 40-60 m, where most landmarks of a fix lie (docs/perception.md: median |error| 0.1°, i.e. σ ≈ 0.15°). 0.25° sits
# at the upper end: under-weighting the bearings costs a little precision, over-weighting them makes the χ² test
# reject good fixes.
DEFAULT_BEARING_SIGMA_RAD = math.radians(0.25)
DEFAULT_ALPHA = 1e-3  # false-alarm probability of the χ² test per fix
_FTOL = 1e-12
_XTOL = 1e-12


@dataclass(frozen=True)
class RangeBearingMeasurement:
    """A range and a bearing to one landmark of the database.

    ``bearing_rad`` is the direction to the landmark in the body frame (counter-clockwise from +x),
    ``bearing_sigma_rad`` its standard deviation, or None to use the range only.
    """

    range: RangeMeasurement
    bearing_rad: float
    bearing_sigma_rad: float | None = DEFAULT_BEARING_SIGMA_RAD

    def __post_init__(self) -> None:
        if not math.isfinite(self.bearing_rad):
            raise ValueError(f"landmark {self.range.landmark_id}: bearing_rad must be finite, got {self.bearing_rad}")
        s = self.bearing_sigma_rad
        if s is not None and not (math.isfinite(s) and s > 0):
            raise ValueError(f"landmark {self.range.landmark_id}: bearing_sigma_rad must be finite and > 0, got {s}")

    @property
    def landmark_id(self) -> str:
        return self.range.landmark_id

    @property
    def position(self) -> tuple[float, float]:
        return self.range.position

    @property
    def sigma_m(self) -> float:
        return self.range.sigma_m


@dataclass(frozen=True, eq=False)
class ResectionFix(Fix):
    """A :class:`Fix` from :func:`resect`: also the heading (rad), its sigma, the 3x3 covariance of (x, y, θ),
    the χ² test's degrees of freedom and the landmark left out by the outlier test (None if none)."""

    heading: float = 0.0
    heading_sigma: float = 0.0
    pose_covariance: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    dof: int = 0
    excluded: str | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        cov = np.array(self.pose_covariance, dtype=float)
        if cov.shape != (3, 3):
            raise ValueError(f"pose_covariance must be 3x3, got shape {cov.shape}")
        cov.setflags(write=False)
        object.__setattr__(self, "pose_covariance", cov)

    @property
    def pose(self) -> tuple[float, float, float]:
        return (self.x, self.y, self.heading)

    def _scalars(self) -> tuple:
        # Fix's equality and hash, with the heading and the 3x3 covariance too.
        extra = (self.heading, self.heading_sigma, self.dof, self.excluded, self.pose_covariance.tobytes())
        return (*super()._scalars(), *extra)


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def residuals(
    pose: np.ndarray,
    positions: np.ndarray,
    ranges: np.ndarray,
    range_sigmas: np.ndarray,
    bearings: np.ndarray,
    bearing_sigmas: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """The normalised residuals ``(predicted − measured)/σ`` and their (m, 3) Jacobian in (x, y, θ).

    Rows: the n ranges, then the bearings whose sigma is finite (``bearing_sigmas`` NaN: left out). Bearing
    residuals are wrapped into [−π, π). A landmark at the pose itself has no direction; its rows are 0 there.
    """
    d = positions - pose[:2]
    rho = np.hypot(d[:, 0], d[:, 1])
    safe = np.where(rho > 0, rho, 1.0)
    r_res = (rho - ranges) / range_sigmas
    j_r = np.zeros((len(ranges), 3))
    j_r[:, 0] = -d[:, 0] / safe / range_sigmas
    j_r[:, 1] = -d[:, 1] / safe / range_sigmas
    has_b = np.isfinite(bearing_sigmas)
    db, sb, rb = d[has_b], bearing_sigmas[has_b], safe[has_b]
    b_res = _wrap(np.arctan2(db[:, 1], db[:, 0]) - pose[2] - bearings[has_b]) / sb
    j_b = np.empty((len(sb), 3))
    j_b[:, 0] = db[:, 1] / rb**2 / sb
    j_b[:, 1] = -db[:, 0] / rb**2 / sb
    j_b[:, 2] = -1.0 / sb
    return np.concatenate([r_res, b_res]), np.vstack([j_r, j_b])


@dataclass(frozen=True)
class _Arrays:
    ids: tuple[str, ...]
    positions: np.ndarray
    ranges: np.ndarray
    range_sigmas: np.ndarray
    bearings: np.ndarray
    bearing_sigmas: np.ndarray

    def without(self, k: int) -> _Arrays:
        keep = [i for i in range(len(self.ids)) if i != k]
        return _Arrays(
            tuple(self.ids[i] for i in keep),
            self.positions[keep],
            self.ranges[keep],
            self.range_sigmas[keep],
            self.bearings[keep],
            self.bearing_sigmas[keep],
        )

    @property
    def dof(self) -> int:
        return len(self.ranges) + int(np.isfinite(self.bearing_sigmas).sum()) - 3


def _arrays(used: Sequence[RangeBearingMeasurement]) -> _Arrays:
    return _Arrays(
        tuple(m.landmark_id for m in used),
        np.array([m.range.position for m in used], dtype=float).reshape(-1, 2),
        np.array([m.range.range_m for m in used]),
        np.array([m.range.sigma_m for m in used]),
        np.array([m.bearing_rad for m in used]),
        np.array([np.nan if m.bearing_sigma_rad is None else m.bearing_sigma_rad for m in used]),
    )


def _start_inside(start: np.ndarray, bounds: Bounds | None) -> np.ndarray:
    if bounds is None:
        return start
    lo, hi = np.array(bounds[:2], dtype=float), np.array(bounds[2:], dtype=float)
    pad = 1e-6 * np.maximum(hi - lo, 1.0)
    return np.concatenate([np.clip(start[:2], lo + pad, hi - pad), start[2:]])


def _solve(a: _Arrays, start: np.ndarray, bounds: Bounds | None) -> tuple[np.ndarray, float, np.ndarray, int]:
    """The least-squares pose, its χ², the normalised Jacobian there and the function evaluations."""

    def fun(q: np.ndarray) -> np.ndarray:
        return residuals(q, a.positions, a.ranges, a.range_sigmas, a.bearings, a.bearing_sigmas)[0]

    def jac(q: np.ndarray) -> np.ndarray:
        return residuals(q, a.positions, a.ranges, a.range_sigmas, a.bearings, a.bearing_sigmas)[1]

    inf = np.inf
    box = (-inf, inf) if bounds is None else ([bounds[0], bounds[1], -inf], [bounds[2], bounds[3], inf])
    sol = least_squares(fun, _start_inside(start, bounds), jac=jac, bounds=box, method="trf", ftol=_FTOL, xtol=_XTOL)
    q = sol.x.copy()
    q[2] = math.remainder(q[2], 2 * math.pi)
    res, j = residuals(q, a.positions, a.ranges, a.range_sigmas, a.bearings, a.bearing_sigmas)
    return q, float(res @ res), j, int(sol.nfev)


def resect(
    measurements: Iterable[RangeBearingMeasurement],
    start: Sequence[float],
    bounds: Bounds | None,
    *,
    min_landmarks: int = 3,
    alpha: float | None = DEFAULT_ALPHA,
) -> ResectionFix | NoFix:
    """The rover's pose from ranges and bearings to known landmarks (see the module docstring for the steps).

    Parameters
    ----------
    measurements
        Ranges and bearings to landmarks; an id measured several times is used once (the smallest range σ).
    start
        Initial pose (x, y, θ): the identification's rigid layout fit or a trilateration fix and its heading.
    bounds
        Map bounds ``(xmin, ymin, xmax, ymax)``; the position stays inside them. ``None``: unbounded.
    min_landmarks
        Fewer distinct landmarks give a NoFix ``"too_few"`` (at least 2: 4 measurements for 3 unknowns).
    alpha
        False-alarm probability of the χ² consistency test (in (0, 1)); None: no test, no outlier search.

    Returns
    -------
    ResectionFix or NoFix
        NoFix codes: ``"too_few"``, ``"ill_conditioned"`` (the Jacobian is rank-deficient at the solution),
        ``"inconsistent"`` (the χ² test fails and no single landmark explains it).
    """
    if min_landmarks < 2:
        raise ValueError(f"min_landmarks must be >= 2, got {min_landmarks}")
    if alpha is not None and not (0.0 < alpha < 1.0):
        raise ValueError(f"alpha must be in (0, 1), got {alpha}")
    q0 = np.array([float(v) for v in start], dtype=float)
    if q0.shape != (3,) or not np.all(np.isfinite(q0)):
        raise ValueError(f"start must be a finite (x, y, theta), got {tuple(start)}")
    used = one_per_landmark(measurements)
    a = _arrays(used)
    n = len(a.ids)
    if n < min_landmarks or a.dof < 1:
        return NoFix(f"need at least {min_landmarks} landmarks, got {n} ({', '.join(a.ids)})", a.ids, "too_few")
    q, chi2, j, nfev = _solve(a, q0, bounds)
    excluded = None
    if alpha is not None and chi2 > chdtri(a.dof, alpha):
        if n - 1 < max(min_landmarks, 3):
            return NoFix(_inconsistent(chi2, a.dof, "too few landmarks to tell which is wrong"), a.ids, "inconsistent")
        best = None
        for k in range(n):
            sub = a.without(k)
            qk, ck, jk, nk = _solve(sub, q, bounds)
            nfev += nk
            if best is None or ck < best[1]:
                best = (qk, ck, jk, sub, a.ids[k])
        qk, ck, jk, sub, dropped = best
        if ck > chdtri(sub.dof, alpha):
            return NoFix(_inconsistent(chi2, a.dof, "no single landmark explains it"), a.ids, "inconsistent")
        q, chi2, j, a, excluded = qk, ck, jk, sub, dropped
    return _fix_at(q, chi2, j, a, nfev, q0, excluded)


def _inconsistent(chi2: float, dof: int, why: str) -> str:
    return f"ranges and bearings are inconsistent (chi2 {chi2:.1f} with {dof} dof): {why}"


def _fix_at(
    q: np.ndarray, chi2: float, j: np.ndarray, a: _Arrays, nfev: int, q0: np.ndarray, excluded: str | None
) -> ResectionFix | NoFix:
    info = j.T @ j
    if np.linalg.cond(info) > 1e12:
        return NoFix("the landmarks do not determine the pose (singular information matrix)", a.ids, "ill_conditioned")
    cov = np.linalg.inv(info)
    cov = 0.5 * (cov + cov.T)
    r_res = np.hypot(*(a.positions - q[:2]).T) - a.ranges
    return ResectionFix(
        x=float(q[0]),
        y=float(q[1]),
        covariance=cov[:2, :2],
        residual_rms_m=float(np.sqrt(np.mean(r_res**2))),
        landmarks=a.ids,
        iterations=nfev,
        method="resection",
        initial=(float(q0[0]), float(q0[1])),
        chi2=chi2,
        heading=float(q[2]),
        heading_sigma=float(math.sqrt(cov[2, 2])),
        pose_covariance=cov,
        dof=a.dof,
        excluded=excluded,
    )
