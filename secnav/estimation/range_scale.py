"""A range-scale monitor: finds a common scale error on every range (a stereo rig off its calibration) and
re-calibrates.

A stereo rig whose true baseline is ``E`` times its calibration measures every depth as ``Z = f B_cal / d``, so
every 3-D point it triangulates lies on its true camera ray at ``1/E`` of its distance: all ranges are scaled by
the same factor ``k = 1/E`` and no bearing changes (the ``baseline_error`` fault, docs/faults.md). Such a fault is
common to every landmark, so neither RAIM's snapshot test (:mod:`secnav.perception.raim`) nor the landmark
monitor (:mod:`secnav.estimation.landmark_monitor`) can exclude it: both look for one landmark at odds with the
others, and under a scale error the monitor declared good landmarks moved (docs/integrity.md). The bearings give
it away: they fix the pose without any scale, and the ranges then measure it.

Per capture with at least :attr:`RangeScaleConfig.min_landmarks` landmarks, the pose and the log-scale
``λ = ln k`` are fitted together (:func:`scale_fit`, Gauss-Newton), in the left camera's frame, where the scale
acts (a range from the rover's reference point is not exactly scaled: the camera sits ``camera_xy_body`` from
it). For a landmark at ``l`` seen from the pose ``(x, y, θ)``::

    q = R(θ)ᵀ (l − p) − c_b                          the landmark in the body frame, from the camera
    ρ = e^λ ‖q‖,   β = atan2(q_y, q_x)                its measured camera distance and bearing

with the measurement sigmas of the landmark monitor (the reported range sigma and the bearing's by range, times
:attr:`RangeScaleConfig.sigma_scale`). A frame counts when its fit is consistent (its χ² below
``chi2.ppf(agree_probability, 2n − 4)``): a landmark moved in that frame, which a free scale cannot explain, makes
the frame say nothing about the scale.

Over the last :attr:`RangeScaleConfig.window` frames, the information-weighted mean ``λ̄`` and its standard
error, the larger of the modelled one ``(Σ w)^-½`` and the frames' own weighted scatter over ``√m`` (the
fitted sigmas are not the whole truth: rendered frames share errors within a frame and from one frame to the
next). The scale is **declared wrong** once, when at least :attr:`RangeScaleConfig.min_frames` frames are in the
window and ``|λ̄|`` exceeds both :attr:`RangeScaleConfig.min_error` and ``z · SE`` (``z`` the two-sided normal
quantile of :attr:`RangeScaleConfig.probability`). From then on the correction is ``1/k̂ = e^{−λ̄}`` of the
current window, applied to every range by the navigator (:meth:`RangeScaleMonitor.correct`); the window keeps
the raw frames, so the estimate keeps improving. ``min_error`` keeps the pipeline's own small range bias
(``sim/assets/sensor_model.json``: |bias| ≤ 0.5 % per range bin) from being "corrected".

Pure: numbers in, a scale out; :mod:`secnav.defences` feeds it and the navigator applies it.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.special import chdtri, ndtri

from secnav.estimation.landmark_monitor import MonitoredLandmark


@dataclass(frozen=True)
class RangeScaleConfig:
    """The range-scale monitor's settings (docs/integrity.md, section 5, gives the reasons)."""

    min_landmarks: int = 3  # per frame: 2n - 4 >= 2 degrees of freedom for the consistency test
    window: int = 25  # frames the estimate averages (5 s at 5 Hz)
    min_frames: int = 5  # no declaration on fewer (1 s at 5 Hz: before the EKF gate's re-initialisation)
    probability: float = 1e-7  # false-alarm probability of one test (two-sided)
    min_error: float = 0.02  # |ln k| below this is never acted on (2 %: four times the pipeline's range bias)
    agree_probability: float = 0.999  # a frame counts when its fit's chi2 is below chi2.ppf(this, 2n - 4)
    sigma_scale: float = 1.5  # the landmark monitor's: reported sigmas are optimistic
    # The bearing sigma by range (the landmark monitor's values, from the fitted sensor model).
    bearing_sigma_rad: float = 0.021
    far_bearing_sigma_rad: float = 0.005
    far_range_m: float = 20.0
    range_sigma_floor_m: float = 0.05

    def __post_init__(self) -> None:
        if self.min_landmarks < 3:
            raise ValueError(f"RangeScaleConfig.min_landmarks must be >= 3 (2n - 4 >= 2), got {self.min_landmarks}")
        if not (self.window >= 1 and 2 <= self.min_frames <= self.window):
            raise ValueError(f"RangeScaleConfig: need 2 <= min_frames <= window, got {self.min_frames}, {self.window}")
        for name in ("probability", "agree_probability"):
            if not 0.0 < getattr(self, name) < 1.0:
                raise ValueError(f"RangeScaleConfig.{name} must be in (0, 1), got {getattr(self, name)}")
        for name in ("min_error", "sigma_scale", "bearing_sigma_rad", "far_bearing_sigma_rad", "range_sigma_floor_m"):
            if not getattr(self, name) > 0:
                raise ValueError(f"RangeScaleConfig.{name} must be > 0, got {getattr(self, name)}")

    @property
    def z(self) -> float:
        """The two-sided normal quantile of :attr:`probability`."""
        return float(-ndtri(0.5 * self.probability))


@dataclass(frozen=True)
class ScaleFit:
    """One frame's fit: the pose (x, y, θ), ``log_scale`` (``ln k``), its sigma, the χ² and its dof."""

    pose: tuple[float, float, float]
    log_scale: float
    log_scale_sigma: float
    chi2: float
    dof: int


def camera_measurements(
    landmarks: Sequence[MonitoredLandmark], camera_xy_body: tuple[float, float]
) -> tuple[np.ndarray, np.ndarray]:
    """Each landmark's measured distance and bearing from the camera (body axes), from its range and bearing
    from the reference point."""
    r = np.array([lm.range_m for lm in landmarks], dtype=float)
    b = np.array([lm.bearing_rad for lm in landmarks], dtype=float)
    qx, qy = r * np.cos(b) - camera_xy_body[0], r * np.sin(b) - camera_xy_body[1]
    return np.hypot(qx, qy), np.arctan2(qy, qx)


def predict(
    params: np.ndarray, positions: np.ndarray, camera_xy_body: tuple[float, float]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The camera distances ``e^λ ‖q‖`` and bearings of ``positions`` (n, 2) from ``params`` = (x, y, θ, λ), and
    their (2n, 4) Jacobian (distance rows, then bearing rows)."""
    x, y, th, lam = (float(v) for v in params)
    c, s = math.cos(th), math.sin(th)
    dx, dy = positions[:, 0] - x, positions[:, 1] - y
    qx, qy = c * dx + s * dy - camera_xy_body[0], -s * dx + c * dy - camera_xy_body[1]
    rho = np.maximum(np.hypot(qx, qy), 1e-9)
    k = math.exp(lam)
    # dq/dx = -R^T[:, 0], dq/dy = -R^T[:, 1], dq/dθ = (dR^T/dθ) d = (qy + c_y, -(qx + c_x)).
    dq = (
        (-c * np.ones_like(dx), s * np.ones_like(dx)),
        (-s * np.ones_like(dx), -c * np.ones_like(dx)),
        (qy + camera_xy_body[1], -(qx + camera_xy_body[0])),
    )
    n = len(dx)
    J = np.zeros((2 * n, 4))
    for col, (ax, ay) in enumerate(dq):
        J[:n, col] = k * (qx * ax + qy * ay) / rho
        J[n:, col] = (qx * ay - qy * ax) / rho**2
    J[:n, 3] = k * rho
    return k * rho, np.arctan2(qy, qx), J


def _bearing_sigma(range_m: np.ndarray, config: RangeScaleConfig) -> np.ndarray:
    return np.where(range_m >= config.far_range_m, config.far_bearing_sigma_rad, config.bearing_sigma_rad)


def scale_fit(
    landmarks: Sequence[MonitoredLandmark],
    start: Sequence[float],
    camera_xy_body: tuple[float, float],
    config: RangeScaleConfig | None = None,
    iterations: int = 8,
) -> ScaleFit | None:
    """The pose and log range scale that best fit one frame's landmarks (Gauss-Newton from ``start`` (x, y, θ)
    and ``λ = 0``); None with fewer than ``config.min_landmarks`` landmarks or a singular fit (e.g. the rover on
    the circle through three landmarks, where the bearings do not fix the position)."""
    config = config or RangeScaleConfig()
    if len(landmarks) < config.min_landmarks:
        return None
    return _fit(landmarks, start, camera_xy_body, config, iterations)


def _fit(
    landmarks: Sequence[MonitoredLandmark],
    start: Sequence[float],
    camera_xy_body: tuple[float, float],
    config: RangeScaleConfig,
    iterations: int = 8,
) -> ScaleFit | None:
    """:func:`scale_fit` on at least 2 landmarks (4 measurements for the 4 unknowns; 0 degrees of freedom)."""
    if len(landmarks) < 2:
        return None
    pos = np.array([lm.position for lm in landmarks], dtype=float)
    z_rho, z_beta = camera_measurements(landmarks, camera_xy_body)
    s_rho = config.sigma_scale * np.maximum([lm.sigma_m for lm in landmarks], config.range_sigma_floor_m)
    s_beta = config.sigma_scale * _bearing_sigma(np.array([lm.range_m for lm in landmarks]), config)
    sig = np.concatenate([s_rho, s_beta])
    q = np.array([*(float(v) for v in list(start)[:3]), 0.0])
    for _ in range(iterations + 1):
        rho, beta, J = predict(q, pos, camera_xy_body)
        res = np.concatenate([z_rho - rho, _wrap(z_beta - beta)]) / sig
        Jn = J / sig[:, None]
        A = Jn.T @ Jn
        if not np.linalg.cond(A) < 1e10:
            return None
        step = np.linalg.solve(A, Jn.T @ res)
        q += step
        if float(np.abs(step).max()) < 1e-7:
            break
    rho, beta, J = predict(q, pos, camera_xy_body)
    res = np.concatenate([z_rho - rho, _wrap(z_beta - beta)]) / sig
    Jn = J / sig[:, None]
    cov = np.linalg.inv(Jn.T @ Jn)
    return ScaleFit(
        (float(q[0]), float(q[1]), float(math.remainder(q[2], 2 * math.pi))),
        float(q[3]),
        float(math.sqrt(cov[3, 3])),
        float(res @ res),
        2 * len(landmarks) - 4,
    )


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


@dataclass(frozen=True)
class ScaleDeclaration:
    """The range scale declared wrong: when, the scale ``k`` (measured / true range), its standard error of
    ``ln k``, and the frames it rests on."""

    t: float
    scale: float
    log_scale_se: float
    frames: int


@dataclass(frozen=True)
class _Frame:
    """One counted frame: its landmark ids and ``(λ, σ_λ)`` of the fit with all of them (key None) and without
    each (key: the id left out; absent where that fit was singular)."""

    ids: frozenset[str]
    fits: dict[str | None, tuple[float, float]]


@dataclass
class RangeScaleMonitor:
    """One episode's range-scale estimate: the window of frame fits and the declaration, if any."""

    camera_xy_body: tuple[float, float]
    config: RangeScaleConfig = field(default_factory=RangeScaleConfig)

    def __post_init__(self) -> None:
        self._frames: deque[_Frame] = deque(maxlen=self.config.window)
        self.declared: ScaleDeclaration | None = None
        self.frames_used = 0
        self.frames_rejected = 0  # fits that were inconsistent
        self.max_abs_log_scale = 0.0  # the largest |λ̄| of a window of >= min_frames before any declaration

    def estimate(self, without: str | None = None) -> tuple[float, float, int]:
        """The window's ``(λ̄, SE, m)`` (NaN and 0 frames when empty); ``without``: from every frame's fit
        without that landmark (the frames that have it and no such fit are left out)."""
        pairs = []
        for f in self._frames:
            key = without if without in f.ids else None
            if key in f.fits:
                pairs.append(f.fits[key])
        m = len(pairs)
        if m == 0:
            return math.nan, math.nan, 0
        lam = np.array([p[0] for p in pairs])
        w = 1.0 / np.array([p[1] for p in pairs]) ** 2
        mean = float(np.sum(w * lam) / np.sum(w))
        se = float(np.sum(w) ** -0.5)
        if m >= 2:
            scatter = float(np.sum(w * (lam - mean) ** 2) / np.sum(w)) * m / (m - 1)
            se = max(se, math.sqrt(scatter / m))
        return mean, se, m

    def _fails(self, without: str | None) -> bool:
        c = self.config
        lam, se, m = self.estimate(without)
        return m >= c.min_frames and abs(lam) >= c.min_error and abs(lam) >= c.z * se

    @property
    def scale(self) -> float:
        """The range scale ``k`` the navigator corrects by: the window's estimate once declared, else 1."""
        if self.declared is None:
            return 1.0
        lam, _, m = self.estimate()
        return math.exp(lam) if m else self.declared.scale

    def update(
        self, t: float, state: Sequence[float], landmarks: Sequence[MonitoredLandmark]
    ) -> ScaleDeclaration | None:
        """One capture's landmarks (raw ranges, as measured) and the prior ``state`` (starts the fit). Returns the
        declaration when it is made at this capture."""
        c = self.config
        fit = scale_fit(landmarks, state, self.camera_xy_body, c)
        if fit is None:
            return None
        if fit.chi2 >= float(chdtri(fit.dof, 1.0 - c.agree_probability)):
            self.frames_rejected += 1
            return None
        self.frames_used += 1
        fits: dict[str | None, tuple[float, float]] = {None: (fit.log_scale, fit.log_scale_sigma)}
        for k, lm in enumerate(landmarks):
            sub = _fit(list(landmarks[:k]) + list(landmarks[k + 1 :]), fit.pose, self.camera_xy_body, c)
            if sub is not None:
                fits[lm.id] = (sub.log_scale, sub.log_scale_sigma)
        self._frames.append(_Frame(frozenset(lm.id for lm in landmarks), fits))
        if self.declared is not None:
            return None
        # A common scale error shows whichever landmark is left out; one that goes away without a landmark is
        # that landmark's fault (moved, misidentified), not the rig's: with a landmark moved 3 m among 4 in view
        # (tests/test_defences.py) the all-landmark fits alone declared a scale error.
        lam, se, m = self.estimate()
        if m >= c.min_frames:
            self.max_abs_log_scale = max(self.max_abs_log_scale, abs(lam))
        ids = set().union(*(f.ids for f in self._frames))
        if self._fails(None) and all(self._fails(i) for i in sorted(ids)):
            self.declared = ScaleDeclaration(float(t), math.exp(lam), se, m)
            return self.declared
        return None

    def correct(self, range_m: float, bearing_rad: float) -> tuple[float, float]:
        """A range and bearing from the reference point, as a rig at the estimated scale would have measured them
        correctly: the camera-frame point moved along its ray by ``1/k``."""
        k = self.scale
        if k == 1.0:
            return range_m, bearing_rad
        cx, cy = self.camera_xy_body
        qx, qy = range_m * math.cos(bearing_rad) - cx, range_m * math.sin(bearing_rad) - cy
        px, py = cx + qx / k, cy + qy / k
        return math.hypot(px, py), math.atan2(py, px)
