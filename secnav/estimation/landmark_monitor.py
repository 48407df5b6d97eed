"""A per-landmark consistency monitor across time: declares a landmark *moved* and excludes it for good.

The snapshot test of :mod:`secnav.perception.raim` looks at one fix. A landmark moved by a few metres, or one
that creeps (a slow spoof), can stay under a per-fix threshold while it drags every fix it takes part in. What
gives it away is persistence: its innovations against the navigator's prediction stay large, frame after frame,
while the other landmarks of the same frames agree with the prediction. This module keeps that evidence.

Per capture, for each landmark used, its innovation against the prior (the estimate before this capture's
correction)::

    y = [r, b] - h(x_prior)                         (:mod:`secnav.estimation.landmark_model`)
    S = H P_prior Hᵀ + s² R,  R = diag(max(σ_r, floor)², σ_b²)
    NIS = yᵀ S⁻¹ y                                   ~ χ²(2) for a landmark where the map has it

with ``s`` = :attr:`MonitorConfig.sigma_scale` (the fitted ranges scatter up to ~25 % wider than the sigma the
pipeline reports, docs/integrity.md) and the prior covariance floored (:attr:`MonitorConfig.position_sigma_floor_m`,
``heading_sigma_floor_rad``), so an over-confident filter does not turn noise into evidence.

- **Others agree.** A frame counts as evidence about landmark ``i`` only when at least
  :attr:`MonitorConfig.min_agreeing` *other* landmarks of the frame are consistent (their NIS below
  ``chi2.ppf(agree_probability, 2)``): if the others disagree too, the estimate is off, not the landmark, and the
  frame says nothing about ``i``.
- **Evidence from the snapshot test.** A landmark that RAIM excluded from this frame's fix has no innovation
  here (the model sensor reports only the landmarks a fix used); it counts with :attr:`MonitorConfig.raim_nis`,
  the χ²(2) value the per-fix test's false-alarm probability corresponds to: the frame's other landmarks agreed
  without it (that is what the exclusion means).
- **Windowed test.** Over a landmark's last :attr:`MonitorConfig.window` evidence frames (at least
  :attr:`MonitorConfig.min_observations`), ``Σ NIS`` is χ²(2m) for ``m`` frames under the no-fault hypothesis;
  the landmark is declared moved when the sum reaches ``chi2.ppf(1 − probability, 2m)``. A window (not a
  CUSUM from the start) forgets old frames, so a fault that begins late is found as fast as an early one.
- **Exclusion is final**: a declared landmark is left out of every later fix of the episode.

Pure: numbers in, ids out; the navigator feeds it and acts on what it declares.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.special import chdtri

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
    min_agreeing: int = 2  # other landmarks that must agree for a frame to count as evidence
    bearing_sigma_rad: float = 0.02  # as EstimatorConfig.landmark_bearing_sigma_rad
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
        for name in ("sigma_scale", "bearing_sigma_rad", "range_sigma_floor_m", "raim_nis"):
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
    """The landmark's NIS against the prior (module docstring); ``covariance`` is the 4 x 4 state covariance."""
    return landmark_innovation(state, covariance, landmark, config)[0]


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
    sr = max(float(landmark.sigma_m), config.range_sigma_floor_m)
    R = config.sigma_scale**2 * np.diag([sr * sr, config.bearing_sigma_rad**2])
    S = H @ P @ H.T + R
    return float(y @ np.linalg.solve(S, y)), math.hypot(float(y[0]), float(y[1]) * float(landmark.range_m))


@dataclass
class LandmarkMonitor:
    """The monitor's state over one episode: per landmark its recent evidence, and the landmarks declared."""

    config: MonitorConfig = field(default_factory=MonitorConfig)

    def __post_init__(self) -> None:
        self._evidence: dict[str, deque[float]] = {}
        self._offsets: dict[str, deque[float]] = {}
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
        covariance: np.ndarray,
        landmarks: Iterable[MonitoredLandmark],
        raim_excluded: Iterable[str] = (),
    ) -> tuple[Declaration, ...]:
        """One capture: the used ``landmarks`` (measured against the prior ``state``, ``covariance``) and the ids
        the snapshot test excluded from it. Returns the landmarks declared moved at this capture."""
        c = self.config
        lms = [lm for lm in landmarks if lm.id not in self.declared]
        inno = {lm.id: landmark_innovation(state, covariance, lm, c) for lm in lms}
        nis = {i: v[0] for i, v in inno.items()}
        self.last_nis = nis
        agree_gate = float(chdtri(2, 1.0 - c.agree_probability))
        agreeing = {i for i, v in nis.items() if v < agree_gate}
        evidence = dict(nis)
        for i in raim_excluded:
            if i not in self.declared:
                evidence[i] = c.raim_nis
        new = []
        for i, value in evidence.items():
            others = len(agreeing - {i})
            if others < c.min_agreeing or not math.isfinite(value):
                continue
            window = self._evidence.setdefault(i, deque(maxlen=c.window))
            window.append(value)
            if i in inno:
                self._offsets.setdefault(i, deque(maxlen=c.window)).append(inno[i][1])
            if len(window) < c.min_observations:
                continue
            total, threshold = float(sum(window)), self.threshold(len(window))
            if total >= threshold:
                self.declared[i] = Declaration(i, float(t), total, threshold, len(window))
                new.append(self.declared[i])
        return tuple(new)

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
