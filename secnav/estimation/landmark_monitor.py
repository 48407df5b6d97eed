"""A per-landmark consistency monitor across time: declares a landmark *moved* and excludes it for good.

The snapshot test of :mod:`secnav.perception.raim` looks at one fix. A landmark moved by a few metres, or one
that creeps (a slow spoof), can stay under a per-fix threshold while it drags every fix it takes part in. What
gives it away is persistence: its innovations against the navigator's prediction stay large, frame after frame,
while the other landmarks of the same frames agree with the prediction. This module keeps that evidence.

Per capture, for each landmark ``i`` used, its innovation against the pose the *other* landmarks of the frame give
(leave-one-out: the filter's own prediction would carry the faulty landmark's pull from earlier frames and put
the blame on a good one, which a first version of this monitor did on the battlefield)::

    pose_−i, Σ_−i = the weighted least-squares pose (x, y, θ) of the others' ranges and bearings (:func:`pose_from`)
    y = [r_i, b_i] − h_i(pose_−i)                     (:mod:`secnav.estimation.landmark_model`)
    S = H Σ_−i Hᵀ + s² R_i,  R_i = diag(max(σ_r, floor)², σ_b²)
    NIS_i = yᵀ S⁻¹ y                                   ~ χ²(2) where the map has landmark i right

with ``s`` = :attr:`MonitorConfig.sigma_scale` (the fitted ranges scatter up to ~25 % wider than the sigma the
pipeline reports, docs/integrity.md) and Σ floored (:attr:`MonitorConfig.position_sigma_floor_m`,
``heading_sigma_floor_rad``).

- **Others agree.** The frame counts as evidence about ``i`` only when at least :attr:`MonitorConfig.min_agreeing`
  others are left and their own fit is consistent (its χ² below ``chi2.ppf(agree_probability, 2(n−1) − 3)``): if
  the others disagree among themselves, the frame says nothing about ``i``.
- **Evidence from the snapshot test.** A landmark that RAIM excluded from this frame's fix has no measurement
  here (the model sensor reports only the landmarks a fix used); when the rest of the frame is consistent it
  counts with :attr:`MonitorConfig.raim_nis`, the χ²(2) value of the per-fix test's false-alarm probability.
- **Windowed test.** Over a landmark's last :attr:`MonitorConfig.window` evidence frames (at least
  :attr:`MonitorConfig.min_observations`), ``Σ NIS`` is χ²(2m) for ``m`` frames under the no-fault hypothesis;
  the landmark is declared moved when the sum reaches ``chi2.ppf(1 − probability, 2m)``. A window (not a
  CUSUM from the start) forgets old frames, so a fault that begins late is found as fast as an early one.
- **One at a time**: at most one landmark is declared per capture: of those whose window fails, the one whose
  removal leaves the most consistent fit over the window (the others' summed χ², RAIM's exclusion rule); the
  other landmarks' windows are then cleared (they were tested against poses the moved landmark helped make).
- **Exclusion is final**: a declared landmark is left out of every later fix of the episode.

Pure: numbers in, ids out; the navigator feeds it and acts on what it declares.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.special import chdtrc, chdtri

from secnav.estimation.landmark_model import landmark_h, landmark_jacobian, range_bearing_residual
from secnav.estimation.motion import THETA, X, Y


@dataclass(frozen=True)
class MonitorConfig:
    """The monitor's thresholds (docs/integrity.md gives the reasons and the measured false-alarm rate)."""

    window: int = 10  # evidence frames per landmark the test sums over (2 s at 5 Hz)
    min_observations: int = 4  # no landmark is declared on fewer
    probability: float = 1e-7  # false-alarm probability of one windowed test
    sigma_scale: float = 1.5  # measurement sigmas x this (the reported range sigma is optimistic, near bin)
    agree_probability: float = 0.99  # another landmark agrees when its NIS is below chi2.ppf(this, 2)
    # Other landmarks that must agree for a frame to count as evidence: 3 (4 in view), as RAIM needs 4 to exclude;
    # with 2 others a fault in one of them leaks into the pose and blames the landmark tested (seen on the
    # battlefield with 3 in view: two good landmarks declared with the moved one).
    min_agreeing: int = 3
    # The bearing's sigma by range, from the fitted sensor model (sim/assets/sensor_model.json: 0.021 rad below
    # 20 m, 0.005 at 20-40 m, 0.003 at 40-60 m; the larger of the far bins): the far bearings are what tells a
    # landmark moved sideways.
    bearing_sigma_rad: float = 0.021
    far_bearing_sigma_rad: float = 0.005
    far_range_m: float = 20.0
    range_sigma_floor_m: float = 0.05
    position_sigma_floor_m: float = 0.05  # floors of the prior's sigmas
    heading_sigma_floor_rad: float = 0.005
    raim_nis: float = 13.8  # evidence of a RAIM exclusion: chi2.ppf(1 - 1e-3, 2), the per-fix test's alpha

    def __post_init__(self) -> None:
        if not (self.window >= 1 and 1 <= self.min_observations <= self.window):
            raise ValueError(f"MonitorConfig: need 1 <= min_observations <= window, got {self}")
        for name in ("probability", "agree_probability"):
            if not 0.0 < getattr(self, name) < 1.0:
                raise ValueError(f"MonitorConfig.{name} must be in (0, 1), got {getattr(self, name)}")
        for name in ("sigma_scale", "bearing_sigma_rad", "far_bearing_sigma_rad", "range_sigma_floor_m", "raim_nis"):
            if not getattr(self, name) > 0:
                raise ValueError(f"MonitorConfig.{name} must be > 0, got {getattr(self, name)}")
        if self.min_agreeing < 1:
            raise ValueError(f"MonitorConfig.min_agreeing must be >= 1, got {self.min_agreeing}")


@dataclass(frozen=True)
class MonitoredLandmark:
    """One landmark of a capture: id, map position, measured range (m) and bearing (rad), the range's sigma."""

    id: str
    position: tuple[float, float]
    range_m: float
    bearing_rad: float
    sigma_m: float


@dataclass(frozen=True)
class Declaration:
    """A landmark declared moved: when, and the windowed statistic against its threshold."""

    id: str
    t: float
    statistic: float
    threshold: float
    frames: int


def landmark_nis(
    state: Sequence[float], covariance: np.ndarray, landmark: MonitoredLandmark, config: MonitorConfig
) -> float:
    """The landmark's NIS against a pose ``state`` with 4 x 4 ``covariance`` (floored as the module says)."""
    return landmark_innovation(state, covariance, landmark, config)[0]


def _bearing_sigma(range_m: np.ndarray | float, config: MonitorConfig) -> np.ndarray:
    far = np.asarray(range_m, dtype=float) >= config.far_range_m
    return np.where(far, config.far_bearing_sigma_rad, config.bearing_sigma_rad)


def _R(landmark: MonitoredLandmark, config: MonitorConfig) -> np.ndarray:
    sr = max(float(landmark.sigma_m), config.range_sigma_floor_m)
    sb = float(_bearing_sigma(landmark.range_m, config))
    return config.sigma_scale**2 * np.diag([sr * sr, sb * sb])


def landmark_innovation(
    state: Sequence[float], covariance: np.ndarray, landmark: MonitoredLandmark, config: MonitorConfig
) -> tuple[float, float]:
    """(NIS, the innovation's length in metres: range residual and bearing residual x range, combined)."""
    x = np.asarray(state, dtype=float)
    P = np.array(covariance, dtype=float)
    floors = {X: config.position_sigma_floor_m, Y: config.position_sigma_floor_m, THETA: config.heading_sigma_floor_rad}
    for i, s in floors.items():
        P[i, i] = max(P[i, i], s * s)
    H = landmark_jacobian(x, landmark.position)
    y = range_bearing_residual(np.array([landmark.range_m, landmark.bearing_rad]), landmark_h(x, landmark.position))
    S = H @ P @ H.T + _R(landmark, config)
    return float(y @ np.linalg.solve(S, y)), math.hypot(float(y[0]), float(y[1]) * float(landmark.range_m))


def pose_from(
    landmarks: Sequence[MonitoredLandmark], start: Sequence[float], config: MonitorConfig, iterations: int = 6
) -> tuple[np.ndarray, np.ndarray, float, int] | None:
    """The pose (x, y, θ, v = start's) that best fits the landmarks' ranges and bearings (Gauss-Newton from
    ``start``, weights ``R⁻¹`` as :func:`landmark_innovation`'s), its 4 x 4 covariance (v's row and column 0), the
    fit's χ² and its degrees of freedom; None with fewer than 2 landmarks (4 measurements) or a singular fit."""
    if len(landmarks) < 2:
        return None
    pos = np.array([lm.position for lm in landmarks], dtype=float)
    z_r = np.array([lm.range_m for lm in landmarks], dtype=float)
    z_b = np.array([lm.bearing_rad for lm in landmarks], dtype=float)
    sr = config.sigma_scale * np.maximum([lm.sigma_m for lm in landmarks], config.range_sigma_floor_m)
    sb = config.sigma_scale * _bearing_sigma(z_r, config)
    x = np.array(start, dtype=float).reshape(-1)[:4].copy()
    for _ in range(iterations + 1):
        d = pos - x[:2]
        r = np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-9)
        res = np.concatenate([(z_r - r) / sr, _wrap(z_b - (np.arctan2(d[:, 1], d[:, 0]) - x[THETA])) / sb])
        J = np.zeros((2 * len(r), 3))  # of the normalised prediction
        J[: len(r), 0], J[: len(r), 1] = -d[:, 0] / r / sr, -d[:, 1] / r / sr
        J[len(r) :, 0], J[len(r) :, 1], J[len(r) :, 2] = d[:, 1] / r**2 / sb, -d[:, 0] / r**2 / sb, -1.0 / sb
        A = J.T @ J
        if not np.linalg.det(A) > 1e-12 * np.trace(A) ** 3:  # singular: the landmarks do not fix the pose
            return None
        step = np.linalg.solve(A, J.T @ res)
        if float(np.abs(step).max()) < 1e-5:  # m and rad: far below the noise
            break
        x[:3] += step
    P = np.zeros((4, 4))
    P[:3, :3] = np.linalg.inv(A)
    return x, P, float(res @ res), 2 * len(r) - 3


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


@dataclass
class LandmarkMonitor:
    """The monitor's state over one episode: per landmark its recent evidence, and the landmarks declared."""

    config: MonitorConfig = field(default_factory=MonitorConfig)

    def __post_init__(self) -> None:
        self._evidence: dict[str, deque[float]] = {}
        self._offsets: dict[str, deque[float]] = {}
        self._others_fit: dict[str, deque[tuple[float, float]]] = {}  # per evidence frame: the others' (χ², dof)
        self.declared: dict[str, Declaration] = {}
        self.last_nis: dict[str, float] = {}

    @property
    def excluded(self) -> frozenset[str]:
        return frozenset(self.declared)

    def threshold(self, frames: int) -> float:
        """``chi2.ppf(1 - probability, 2 frames)``: the windowed sum's threshold."""
        return float(chdtri(2 * frames, self.config.probability))

    def update(
        self,
        t: float,
        state: Sequence[float],
        landmarks: Iterable[MonitoredLandmark],
        raim_excluded: Iterable[str] = (),
    ) -> tuple[Declaration, ...]:
        """One capture: the used ``landmarks`` and the ids the snapshot test excluded from it; ``state`` (the prior
        estimate) only starts the pose fits. Returns the landmarks declared moved at this capture."""
        c = self.config
        lms = [lm for lm in landmarks if lm.id not in self.declared]
        inno: dict[str, tuple[float, float]] = {}
        agreeing: dict[str, int] = {}
        consistency: dict[str, tuple[float, float]] = {}  # the others' own fit (χ², dof), per tested landmark
        for k, lm in enumerate(lms):
            others = lms[:k] + lms[k + 1 :]
            fit = pose_from(others, state, c)
            if fit is None:
                continue
            pose, cov, chi2, dof = fit
            # The others agree with each other: their own fit is consistent, and each of them sits inside it.
            if dof >= 1 and chi2 >= float(chdtri(dof, 1.0 - c.agree_probability)):
                continue
            inno[lm.id] = landmark_innovation(pose, cov, lm, c)
            agreeing[lm.id] = len(others)
            consistency[lm.id] = (float(chi2), float(dof))
        nis = {i: v[0] for i, v in inno.items()}
        self.last_nis = nis
        evidence = {i: v for i, v in nis.items() if agreeing[i] >= c.min_agreeing}
        raim_excluded = [i for i in raim_excluded if i not in self.declared]
        if raim_excluded and len(lms) >= c.min_agreeing:
            fit = pose_from(lms, state, c)
            consistent = fit is not None and (fit[3] < 1 or fit[2] < float(chdtri(fit[3], 1.0 - c.agree_probability)))
            for i in raim_excluded:
                if consistent:
                    evidence[i] = c.raim_nis
        for i, value in evidence.items():
            if math.isfinite(value):
                self._evidence.setdefault(i, deque(maxlen=c.window)).append(value)
                self._others_fit.setdefault(i, deque(maxlen=c.window)).append(consistency.get(i, (0.0, 0.0)))
                if i in inno:
                    self._offsets.setdefault(i, deque(maxlen=c.window)).append(inno[i][1])
        # One declaration per capture at most. Of the landmarks whose window fails the test, the one whose removal
        # leaves the most consistent fit (the largest p-value of the others' χ²: RAIM's exclusion rule): a moved
        # landmark also inflates the others' tests (it is among their "others"), and where it came into a view of
        # 4 already metres off (it crept while 3 were in view, nothing tested it) a good landmark's NIS was as
        # large as its own; blaming the frame's largest NIS declared the good one (pc3-p1, spoof_ramp=0.5).
        failing = []
        for i, v in evidence.items():
            window = self._evidence.get(i, ())
            if not math.isfinite(v) or len(window) < c.min_observations:
                continue
            total = float(sum(window))
            if total >= self.threshold(len(window)):
                fits = self._others_fit.get(i, ())
                chi2, dof = sum(f[0] for f in fits), sum(f[1] for f in fits)
                # A RAIM-excluded frame adds (0, 0): RAIM found the fit without it consistent.
                failing.append((float(chdtrc(dof, chi2)) if dof >= 1 else 1.0, total, i))
        if not failing:
            return ()
        _, total, worst = max(failing)
        window = self._evidence[worst]
        threshold = self.threshold(len(window))
        self.declared[worst] = Declaration(worst, float(t), total, threshold, len(window))
        # The evidence gathered on the others while the moved landmark was among their references is void.
        self._evidence = {worst: window}
        self._others_fit = {}
        self._offsets = {k: v for k, v in self._offsets.items() if k == worst}
        return (self.declared[worst],)

    def suspect_offset_m(self, probability: float = 1e-3) -> float:
        """The largest mean innovation length (m) among landmarks not declared whose windowed sum already fails a
        looser test (``probability``): a detected, not yet excluded fault, for the protection level."""
        worst = 0.0
        for i, window in self._evidence.items():
            if i in self.declared or len(window) < self.config.min_observations:
                continue
            if float(sum(window)) >= float(chdtri(2 * len(window), probability)) and self._offsets.get(i):
                worst = max(worst, float(np.mean(self._offsets[i])))
        return worst
