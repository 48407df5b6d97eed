"""The paper's two navigation estimators, and a tightly coupled third, behind one interface.

- :class:`EkfEstimator` (approach 2, BMM + EKF + LanBLoc): the EKF on the battlefield motion model predicts
  every control tick and fuses each LanBLoc fix (position with the fix's own covariance, gated by chi-square).
- :class:`FixEstimator` (approach 1, BMM + LanBLoc): the motion model dead-reckons between fixes and the latest
  fix replaces the position outright.
- :class:`LandmarkEkfEstimator` (``ekf-landmarks``, beyond the paper): the same EKF, but instead of the fix it
  fuses each identified landmark's range and bearing against the map (known data association from LanBLoc's
  identification), each gated on its own; the bearings are what keeps the heading, so no separate heading.

Both use the same odometry, which is what the rover's sensors give every tick (the choice the paper leaves
open, "velocity from the measurement sensor"):

- the **control** of the motion model is ``(v_desired, dtheta)`` with the commanded speed and the heading
  change the gyro measured over the tick (the command's own dtheta is what was asked, the gyro says what
  happened: wheel slip and the drive's lag are in the second, not the first);
- the wheel encoders' mean speed updates ``v`` (EKF: ``update_speed``; approach 1: it replaces ``v``);
- LanBLoc's heading (bearings to the landmarks of a fix, see :mod:`secnav.perception.lanbloc`) is fused in
  the EKF as a measurement of theta with an angle-aware residual, and replaces theta in approach 1.
  Without it the heading would drift with the gyro's bias and noise; ``fuse_heading=False`` turns it off.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from secnav.estimation.ekf import ExtendedKalmanFilter, UpdateResult
from secnav.estimation.landmark_model import LandmarkMeasurement
from secnav.estimation.motion import THETA, MotionLimits, ProcessNoise, V, jacobian_state, step, wrap_angle


@dataclass(frozen=True)
class EstimatorConfig:
    """Noise levels and initial uncertainty (the paper gives none; see docs/navigation.md for the choices)."""

    init_sigma_xy_m: float = 0.5  # the start pose is the mission's start point, known to about this
    init_sigma_theta_rad: float = 0.05
    init_sigma_v: float = 0.05
    # Process noise densities, from the odometry the model is driven by: the gyro's 0.002 rad/s noise per 0.1 s
    # sample integrates to 0.0006 rad/sqrt(s), taken x1.6; 0.01 m/sqrt(s) covers wheel slip on the flat
    # battlefield. Measured on rendered pc2-p5: APE rmse 0.38 m with 0.05 / 0.01, 0.23 m with 0.02 / 0.002,
    # 0.16 m with 0.01 / 0.001 (the filter then averages the fixes instead of following them).
    process_sigma_xy: float = 0.01  # m/sqrt(s): slip and terrain beyond the model
    process_sigma_theta: float = 0.001  # rad/sqrt(s): gyro noise after integration
    process_sigma_v: float = 0.3  # (m/s)/sqrt(s): the drive's response differs from the model's ramp
    odometry_speed_sigma: float = 0.03  # m/s, one tick's encoder speed (quantisation over 0.1 s)
    heading_sigma_floor_rad: float = 0.005
    fuse_heading: bool = True
    gate_probability: float | None = 0.997
    # A tight filter that has drifted (unmodelled slip) would reject every fix as inconsistent and never
    # recover: after this many consecutive gated fixes whose innovations agree (spread below
    # reinit_spread_m: the filter is off, not the fixes), the next one re-initialises the position. Outlier
    # fixes scatter and never trigger it. Measured on rendered pc2-p3: re-initialising after 5 rejections of
    # any kind took APE rmse from 0.24 m to 1.11 m (it jumped to a streak of bad fixes).
    max_consecutive_rejections: int = 10
    reinit_spread_m: float = 1.0
    # A refusal counts towards that run only from a new view: the estimate moved this far or turned this much
    # since the last refusal counted. A standing rover sees one view frame after frame, and its refusals agree
    # because they repeat one error: on rendered pc2-p4, stopped by the fail-safe, ten refusals of one
    # three-landmark view 4.5 m off re-initialised the filter onto it. Moving at the fail-safe's slowest speed
    # (0.36 m/s) a frame is 0.07 m on; the look-around (secnav.guidance.look_around) turns 0.08 rad a frame.
    reinit_new_view_m: float = 0.05
    reinit_new_view_rad: float = 0.05
    # ekf-landmarks: the bearing's sigma. The fitted sensor model (sim/assets/sensor_model.json) has 0.021 rad
    # below 20 m, 0.005 at 20-40 m and 0.003 at 40-60 m (near landmarks: the axis is estimated from the visible
    # surface, whose centre wanders with the view): the largest, so no landmark is over-trusted; far ones then
    # count for less than they could. The range's sigma is the one the pipeline reports, floored like
    # LanBLocConfig.min_range_sigma_m.
    landmark_bearing_sigma_rad: float = 0.02
    landmark_range_sigma_floor_m: float = 0.05

    LANDMARK_FIELDS = ("landmark_bearing_sigma_rad", "landmark_range_sigma_floor_m")
    """Used by ``ekf-landmarks`` only (a summary of another approach leaves them out: its config stays as it was)."""

    def noise(self) -> ProcessNoise:
        s = self.process_sigma_xy
        return ProcessNoise(s, s, self.process_sigma_theta, self.process_sigma_v)


def _heading_residual(z: np.ndarray, hx: np.ndarray) -> np.ndarray:
    return np.array([float(wrap_angle(z[0] - hx[0]))])


class EkfEstimator:
    """Approach 2: the EKF; ``predict`` every tick, ``correct`` on each fix."""

    name = "ekf"

    def __init__(self, start: tuple[float, float, float], limits: MotionLimits, config: EstimatorConfig) -> None:
        c = config
        P0 = np.diag([c.init_sigma_xy_m**2, c.init_sigma_xy_m**2, c.init_sigma_theta_rad**2, c.init_sigma_v**2])
        self.config = config
        self.filter = ExtendedKalmanFilter(
            [start[0], start[1], start[2], 0.0], P0, limits, c.noise(), gate_probability=c.gate_probability
        )
        self.rejected_in_a_row = 0
        self.reinitialisations = 0
        self._rejected_innovations: list[np.ndarray] = []
        self._rejected_at: np.ndarray | None = None  # the estimate's pose at the last refusal counted

    @property
    def state(self) -> np.ndarray:
        return self.filter.x.copy()

    @property
    def covariance(self) -> np.ndarray:
        return self.filter.P.copy()

    def predict(self, v_desired: float, dtheta: float, dt: float, odometry_speed: float | None) -> None:
        self.filter.predict([v_desired, dtheta], dt)
        if odometry_speed is not None:
            self.filter.update_speed(odometry_speed, self.config.odometry_speed_sigma**2, gated=False)

    def correct(
        self,
        xy: tuple[float, float],
        cov: np.ndarray,
        heading: float | None,
        heading_sigma: float | None,
        landmarks: Sequence[LandmarkMeasurement] = (),
    ) -> UpdateResult:
        """Fuse the fix (and its heading); ``landmarks`` is ignored (the paper's approach 2 uses the fix)."""
        z, R = np.asarray(xy, dtype=float), np.asarray(cov, dtype=float)
        res = self.filter.update(z, R)
        if not res.accepted and self._rejected(np.asarray(self.filter.y, dtype=float).copy(), z, R):
            res = UpdateResult(accepted=True, nis=res.nis, gate=res.gate)
        if res.accepted:
            self._clear_rejections()
        if res.accepted and self.config.fuse_heading and heading is not None:
            var = max(heading_sigma or 0.0, self.config.heading_sigma_floor_rad) ** 2
            self.filter.update_generic(
                [heading], [[var]], lambda x: x[THETA : THETA + 1], _heading_jacobian, residual=_heading_residual
            )
        return res

    def _rejected(self, innovation: np.ndarray, z: np.ndarray, R: np.ndarray) -> bool:
        """Count a frame the gate refused. When more than ``max_consecutive_rejections`` in a row have innovations
        that agree (spread below ``reinit_spread_m``), the filter is off, not the fixes: re-initialise to the fix
        ``z, R`` and return True. A refusal from the view of the last one counted is not counted (config)."""
        c = self.config
        pose = self.filter.x[:3].copy()
        if self._rejected_at is not None and not _new_view(pose, self._rejected_at, c):
            return False
        self._rejected_at = pose
        self.rejected_in_a_row += 1
        self._rejected_innovations.append(innovation)
        recent = np.array(self._rejected_innovations[-c.max_consecutive_rejections :])
        if self.rejected_in_a_row > c.max_consecutive_rejections and float(np.sqrt(recent.var(axis=0).sum())) < (
            c.reinit_spread_m
        ):
            self._reinitialise(z, R)
            return True
        return False

    def _clear_rejections(self) -> None:
        self.rejected_in_a_row = 0
        self._rejected_innovations.clear()
        self._rejected_at = None

    def rebase(self, xy: tuple[float, float], cov: np.ndarray) -> UpdateResult:
        """Position := the fix, ungated and not counted as a re-initialisation: the fixes fused so far carried a
        fault that is now corrected (the range-scale defence, :mod:`secnav.defences`), so the estimate they made
        is no evidence against this fix. The refusals so far are forgotten."""
        self._set_position(np.asarray(xy, dtype=float), np.asarray(cov, dtype=float))
        self._clear_rejections()
        return UpdateResult(accepted=True, nis=math.nan, gate=self.filter.gate(2))

    def _reinitialise(self, z: np.ndarray, R: np.ndarray) -> None:
        self._set_position(z, R)
        self.reinitialisations += 1

    def _set_position(self, z: np.ndarray, R: np.ndarray) -> None:
        """Position := the fix, its covariance := the fix's; the position's correlations are dropped."""
        f = self.filter
        f.x[:2] = z
        P = f.P.copy()
        P[:2, :] = 0.0
        P[:, :2] = 0.0
        P[:2, :2] = R
        f.P = P


def _new_view(pose: np.ndarray, last: np.ndarray, config: EstimatorConfig) -> bool:
    """The estimate ``pose`` (x, y, theta) is a new view from ``last``: moved or turned enough (config)."""
    moved = math.hypot(pose[0] - last[0], pose[1] - last[1]) >= config.reinit_new_view_m
    return moved or abs(float(wrap_angle(pose[2] - last[2]))) >= config.reinit_new_view_rad


def _heading_jacobian(x: np.ndarray) -> np.ndarray:
    H = np.zeros((1, 4))
    H[0, THETA] = 1.0
    return H


class FixEstimator:
    """Approach 1: dead reckoning with the motion model, position reset to each fix.

    The approach keeps no covariance of its own: ``covariance`` is the last fix's. With ``propagate_covariance``
    (the integrity fail-safe needs how uncertain dead reckoning has become) it is propagated through the motion
    model's Jacobian and process noise between fixes, as the EKF's, and reset to the fix's (and its heading's) at
    each fix; the state, and so the trajectory, is the same either way.
    """

    name = "lanbloc"

    def __init__(
        self,
        start: tuple[float, float, float],
        limits: MotionLimits,
        config: EstimatorConfig,
        propagate_covariance: bool = False,
    ) -> None:
        self.config = config
        self.limits = limits
        self.x = np.array([start[0], start[1], start[2], 0.0])
        s = config.init_sigma_xy_m
        self._cov = np.diag([s * s, s * s])
        self.propagate_covariance = propagate_covariance
        c = config
        self._P = np.diag([s * s, s * s, c.init_sigma_theta_rad**2, c.init_sigma_v**2])

    @property
    def state(self) -> np.ndarray:
        return self.x.copy()

    @property
    def covariance(self) -> np.ndarray:
        if self.propagate_covariance:
            return self._P.copy()
        P = np.zeros((4, 4))
        P[:2, :2] = self._cov
        return P

    def predict(self, v_desired: float, dtheta: float, dt: float, odometry_speed: float | None) -> None:
        if self.propagate_covariance:
            F = jacobian_state(self.x, [v_desired, dtheta], self.limits, dt)
            P = F @ self._P @ F.T + self.config.noise().Q(dt)
            self._P = 0.5 * (P + P.T)
        self.x = step(self.x, [v_desired, dtheta], self.limits, dt)
        if odometry_speed is not None:
            self.x[V] = odometry_speed
            if self.propagate_covariance:
                self._P[V, :] = 0.0
                self._P[:, V] = 0.0
                self._P[V, V] = self.config.odometry_speed_sigma**2

    def correct(
        self,
        xy: tuple[float, float],
        cov: np.ndarray,
        heading: float | None,
        heading_sigma: float | None,
        landmarks: Sequence[LandmarkMeasurement] = (),
    ) -> UpdateResult:
        """The fix replaces the position (and its heading the heading); ``landmarks`` is ignored."""
        self.x[0], self.x[1] = xy
        self._cov = np.asarray(cov, dtype=float).copy()
        if self.config.fuse_heading and heading is not None:
            self.x[THETA] = wrap_angle(heading)
        if self.propagate_covariance:
            self._reset_covariance(heading is not None and self.config.fuse_heading, heading_sigma)
        return UpdateResult(accepted=True, nis=math.nan, gate=math.inf)

    def rebase(self, xy: tuple[float, float], cov: np.ndarray) -> UpdateResult:
        """As every fix does here: the fix replaces the position (the EKF's :meth:`EkfEstimator.rebase`)."""
        return self.correct(xy, cov, None, None)

    def _reset_covariance(self, heading_replaced: bool, heading_sigma: float | None) -> None:
        """Position (and heading) replaced: their rows of P are the fix's, uncorrelated with the rest."""
        idx = [0, 1, THETA] if heading_replaced else [0, 1]
        P = self._P.copy()
        P[idx, :] = 0.0
        P[:, idx] = 0.0
        P[:2, :2] = self._cov
        if heading_replaced:
            P[THETA, THETA] = max(heading_sigma or 0.0, self.config.heading_sigma_floor_rad) ** 2
        self._P = P


class LandmarkEkfEstimator(EkfEstimator):
    """``ekf-landmarks``: the EKF updated with each identified landmark's range and bearing, not with the fix.

    Prediction, the odometry speed update, the initial covariance and the process noise are approach 2's
    (:class:`EkfEstimator`), so the two differ only in the correction. Each landmark is one 2-D update
    (:meth:`~secnav.estimation.ekf.ExtendedKalmanFilter.update_landmark`), applied in the order given, with
    ``R = diag(max(sigma_m, floor)^2, bearing_sigma^2)`` and its own chi-square gate: a misidentified landmark
    is dropped while the others of the frame still count. The frame counts as accepted if any landmark was.

    Recovery as approach 2's: after ``max_consecutive_rejections`` frames with every landmark gated whose fix
    innovations agree (the filter is off, not the landmarks), the position is re-initialised to the frame's fix.
    """

    name = "ekf-landmarks"

    def __init__(self, start: tuple[float, float, float], limits: MotionLimits, config: EstimatorConfig) -> None:
        super().__init__(start, limits, config)
        self.last_landmark_results: tuple[UpdateResult, ...] = ()

    def correct(
        self,
        xy: tuple[float, float],
        cov: np.ndarray,
        heading: float | None,
        heading_sigma: float | None,
        landmarks: Sequence[LandmarkMeasurement] = (),
    ) -> UpdateResult:
        """Fuse every landmark of the frame; returns accepted = any landmark accepted, nis = their mean NIS."""
        c = self.config
        z, R_fix = np.asarray(xy, dtype=float), np.asarray(cov, dtype=float)
        innovation = z - self.filter.x[:2]  # before any update: the evidence that the filter is off
        results = []
        for lm in landmarks:
            sr = max(float(lm.sigma_m), c.landmark_range_sigma_floor_m)
            R = np.diag([sr * sr, c.landmark_bearing_sigma_rad**2])
            results.append(self.filter.update_landmark(lm.position, lm.range_m, lm.bearing_rad, R))
        self.last_landmark_results = tuple(results)
        gate = self.filter.gate(2)
        nis = float(np.mean([r.nis for r in results])) if results else math.nan
        accepted = any(r.accepted for r in results)
        if not accepted and results and self._rejected(innovation, z, R_fix):
            accepted = True
        if accepted:
            self._clear_rejections()
        return UpdateResult(accepted=accepted, nis=nis, gate=gate)


class DeadReckoningEstimator(FixEstimator):
    """``dead-reckoning``, a baseline beyond the paper: approach 1's prediction (motion model, encoder speed, gyro
    heading change) with every fix ignored.

    ``correct`` reports the fix as accepted although it does not use it, so that the navigator's safety stop (no
    accepted fix for ``max_fix_age_s``), which guards the fix-based estimators, does not end the run: the baseline
    measures how far odometry alone drifts over the whole path.
    """

    name = "dead-reckoning"

    def correct(
        self,
        xy: tuple[float, float],
        cov: np.ndarray,
        heading: float | None,
        heading_sigma: float | None,
        landmarks: Sequence[LandmarkMeasurement] = (),
    ) -> UpdateResult:
        return UpdateResult(accepted=True, nis=math.nan, gate=math.inf)


APPROACHES = ("ekf", "lanbloc", "ekf-landmarks", "dead-reckoning")
"""``ekf``: paper approach 2; ``lanbloc``: approach 1; ``ekf-landmarks``: the tightly coupled EKF; ``dead-reckoning``:
odometry only (a baseline)."""


def make_estimator(
    approach: str,
    start: tuple[float, float, float],
    limits: MotionLimits,
    config: EstimatorConfig | None = None,
    *,
    propagate_covariance: bool = False,
) -> EkfEstimator | FixEstimator:
    """The approach's estimator; ``propagate_covariance``: see :class:`FixEstimator` (the EKFs always do)."""
    config = config or EstimatorConfig()
    if approach == "ekf":
        return EkfEstimator(start, limits, config)
    if approach == "lanbloc":
        return FixEstimator(start, limits, config, propagate_covariance)
    if approach == "ekf-landmarks":
        return LandmarkEkfEstimator(start, limits, config)
    if approach == "dead-reckoning":
        return DeadReckoningEstimator(start, limits, config)
    raise ValueError(f"approach must be one of {APPROACHES}, got {approach!r}")
