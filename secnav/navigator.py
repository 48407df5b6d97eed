"""The navigator: the paper's method as an agent acting on the environment's observations.

``Navigator.act(observation) -> wheel speeds`` each control tick. It sees only what the rover senses (the
stereo pair on capture ticks, the wheel encoders, the gyro, the clock; in ``model`` perception the sensor
model's fix instead of the pair) and what the mission gives it (the landmark database, the safe path, its own
rig calibration and drive geometry, its start pose). Never ground truth.

One tick:

1. odometry: encoder speed ``r (dphi_l + dphi_r) / 2 / dt`` and the gyro's heading change ``omega_z dt``;
2. estimator predict with the motion model (control = last commanded speed, measured heading change), then
   the encoder speed update (:mod:`secnav.estimation.estimators`);
3. on a capture tick: LanBLoc on the pair (``rendered``) or the sensor model's fix (``model``), then the
   estimator's correction (approach ``ekf``: EKF update; ``lanbloc``: the fix replaces the position;
   ``ekf-landmarks``: an EKF update per landmark the fix used, its range and bearing against the map);
4. guidance (:class:`secnav.guidance.controller.Guidance`, the paper's safety check) and the wheel controller.

Safety stop: with no accepted fix for ``max_fix_age_s`` the rover commands zero speed and reports
``status = "no_fix"``; it finishes once stopped.

Defences (:mod:`secnav.defences`, all off by default, docs/integrity.md): RAIM's outcome is read from the fix,
the landmark monitor sees each capture's landmarks against the prior and its exclusions make the navigator redo
the fix without them, the gate's refusals count, and with ``integrity`` the protection-level fail-safe replaces
the ``max_fix_age_s`` timer (``status = "safe_stop"`` when it stopped and the protection level never recovered).
Every tick's HPL and alert limit are in :class:`TickLog` whatever is on.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from secnav.defences import (
    DefenceConfig,
    DefenceEvent,
    DefenceState,
    innovation_length,
    lanbloc_config,
    whitened_innovation,
)
from secnav.description.rover_geometry import left_camera_xy
from secnav.description.scenario import Scenario
from secnav.estimation.estimators import APPROACHES, EstimatorConfig, make_estimator
from secnav.estimation.landmark_model import LandmarkMeasurement
from secnav.estimation.motion import MotionLimits
from secnav.guidance.controller import Guidance, GuidanceCommand, GuidanceConfig, WheelController
from secnav.guidance.look_around import LookAround
from secnav.guidance.safe_path import SafePathGeometry
from secnav.perception.identification import FIX_METHODS, LandmarkIdentifier, LandmarkRef, landmark_refs
from secnav.perception.lanbloc import LanBLoc
from secnav.perception.raim import RaimOutcome
from secnav.perception.results import LanBLocResult
from secnav.perception.stereo import RangeBearing, cut_by_side_border
from secnav.perception.trilateration import Fix

Status = str  # "running" | "goal" | "no_fix" | "safe_stop"


@dataclass(frozen=True)
class NavigatorConfig:
    approach: str = "ekf"  # "ekf" (paper approach 2), "lanbloc" (approach 1) or "ekf-landmarks" (tight EKF)
    # No accepted fix for this long: stop safely. Wheel odometry and the gyro keep the estimate within
    # ~0.3 m over such a gap on the battlefield (measured), a tenth of the 4 m margin.
    max_fix_age_s: float = 30.0
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    guidance: GuidanceConfig = field(default_factory=GuidanceConfig)
    defences: DefenceConfig = field(default_factory=DefenceConfig)
    # LanBLoc's fix (secnav.perception.identification.FIX_METHODS): the paper's trilateration from the ranges, or
    # resection from ranges and bearings together; the rendered pipeline, the sensor model and the re-fix
    # without excluded landmarks all use it.
    fix_method: str = "trilateration"

    def __post_init__(self) -> None:
        if self.approach not in APPROACHES:
            raise ValueError(f"approach must be one of {APPROACHES}, got {self.approach!r}")
        if self.fix_method not in FIX_METHODS:
            raise ValueError(f"fix_method must be one of {FIX_METHODS}, got {self.fix_method!r}")
        if not self.max_fix_age_s > 0:
            raise ValueError(f"max_fix_age_s must be > 0, got {self.max_fix_age_s}")


@dataclass
class TickLog:
    """What the navigator did this tick (for the episode's records and the recording)."""

    command: GuidanceCommand | None = None
    applied: tuple[float, float] = (0.0, 0.0)  # (v_desired, dtheta) actually sent: the guidance's, or the stop's
    wheel_speeds: np.ndarray | None = None
    result: LanBLocResult | None = None  # on capture ticks with rendered perception
    fix_xy: tuple[float, float] | None = None  # the fix this tick, if any (either perception)
    fix_cov: np.ndarray | None = None
    fix_accepted: bool | None = None
    nis: float | None = None
    timings: dict[str, float] = field(default_factory=dict)
    hpl: float = math.nan  # horizontal protection level (m) after this tick's estimate
    alert_limit: float = math.nan  # distance from the estimate to the corridor edge minus the half width (m)
    speed_scale: float = 1.0  # the integrity fail-safe's speed factor (1 without it)
    integrity_mode: str = ""  # "nominal" | "slow" | "stop" with the fail-safe on
    events: tuple[DefenceEvent, ...] = ()


class Navigator:
    """The paper's navigation on one safe path.

    Parameters
    ----------
    scenario
        Mission knowledge: landmark database (via ``localizer``), rover limits and drive geometry, timing.
    geometry
        The safe path's segments and hulls.
    start
        The start pose (x, y, heading) the mission gives.
    localizer
        :class:`~secnav.perception.lanbloc.LanBLoc` for ``rendered`` perception; None for ``model`` (the
        observation then carries the sensor model's fix).
    config
        :class:`NavigatorConfig`.
    """

    def __init__(
        self,
        scenario: Scenario,
        geometry: SafePathGeometry,
        start: tuple[float, float, float],
        localizer: LanBLoc | None = None,
        config: NavigatorConfig | None = None,
    ) -> None:
        self.config = config or NavigatorConfig()
        self.scenario = scenario
        self.geometry = geometry
        self.start = tuple(float(v) for v in start)
        self.localizer = localizer
        self.dt = scenario.timing.control_dt
        self.limits = MotionLimits.from_limits(scenario.rover.limits)
        self.guidance = Guidance(geometry, self.limits, self.dt, self.config.guidance)
        rv = scenario.rover
        self.wheels = WheelController(rv.wheel_radius_m, rv.track_m, self.limits, self.dt)
        self._map = landmark_refs(scenario)  # the database; the model sensor's lm_index counts in this order
        self._map_xy = {lm.id: lm.position for lm in self._map}
        self._by_id = {lm.id: lm for lm in self._map}
        d = self.config.defences
        # Where the stereo ranges start on the body: the rig's calibration (rendered), else the default rig's
        # left camera, as the sensor model's (model).
        self._camera_xy = localizer.rig.camera_xy_body if localizer is not None else left_camera_xy()
        # The fix step again without excluded landmarks: the localizer's own identifier (rendered), else one
        # configured as the sensor model's (model).
        self._identifier = (
            localizer.identifier
            if localizer is not None
            else LandmarkIdentifier(self._map, scenario.bounds, lanbloc_config(scenario, d, self.config.fix_method))
        )
        self.reset()

    def reset(self) -> None:
        d = self.config.defences
        self.estimator = make_estimator(
            self.config.approach, self.start, self.limits, self.config.estimator, propagate_covariance=d.any
        )
        self.defences = DefenceState(d, self._map, self._camera_xy)
        self.look = LookAround(d.look_around, self.dt, self.limits.m)
        self.guidance.reset()
        self._prev_angles: np.ndarray | None = None
        self._last_v_des = 0.0
        self._last_fix_time = 0.0
        self.status: Status = "running"
        self.done = False
        self.fixes = 0
        self.last = TickLog()

    @property
    def estimate(self) -> np.ndarray:
        """[x, y, theta, v]."""
        return self.estimator.state

    def act(self, observation: Mapping[str, Any]) -> np.ndarray:
        log = TickLog()
        t = float(observation["time"])
        t0 = time.perf_counter()
        angles = np.asarray(observation["wheel_angles"], dtype=float)
        if self._prev_angles is not None:
            dphi = angles - self._prev_angles
            v_odo = self.scenario.rover.wheel_radius_m * float(dphi.mean()) / self.dt
            dtheta = float(observation["gyro_z"]) * self.dt
            before = self.estimator.state[:2].copy()
            self.estimator.predict(self._last_v_des, dtheta, self.dt, v_odo)
            self.defences.moved(self.estimator.state[:2] - before)
        self._prev_angles = angles
        log.timings["estimate"] = time.perf_counter() - t0

        self.defences.events = []
        # A lost frame (the `drop` fault, docs/faults.md) is a capture tick that brought no new pair.
        if bool(observation["capture"]) and not bool(observation.get("frame_lost", False)):
            prior, prior_cov = self.estimator.state, self.estimator.covariance
            fix = self._localize(observation, log)
            if self.config.defences.any:
                fix, landmarks = self._defend(t, observation, log, fix, prior, prior_cov)
            else:
                ekf_landmarks = fix is not None and self.config.approach == "ekf-landmarks"
                landmarks = self._landmarks(observation, log) if ekf_landmarks else ()
            if fix is not None:
                xy, cov, heading, heading_sigma = fix
                t1 = time.perf_counter()
                reinits = getattr(self.estimator, "reinitialisations", 0)
                if self.defences.take_rebase():
                    res = self.estimator.rebase(xy, cov)
                else:
                    res = self.estimator.correct(xy, cov, heading, heading_sigma, landmarks)
                log.timings["estimate"] += time.perf_counter() - t1
                log.fix_xy, log.fix_cov, log.fix_accepted, log.nis = xy, cov, res.accepted, res.nis
                self.fixes += 1
                reinit = getattr(self.estimator, "reinitialisations", 0) > reinits
                w = whitened_innovation(xy, prior, prior_cov, cov) if self.config.defences.gate else None
                self.defences.gate(t, res.accepted, innovation_length(xy, prior), reinit, prior, w)
                if res.accepted:
                    self._last_fix_time = t

        t2 = time.perf_counter()
        decision = self._integrity(t, log)
        if decision is None and self.status == "running" and t - self._last_fix_time > self.config.max_fix_age_s:
            self.status = "no_fix"
        cmd = self.guidance(self.estimator.state)
        if self.status in ("no_fix", "safe_stop"):
            v_des, dtheta = 0.0, 0.0
            self.done = abs(self.estimator.state[3]) < self.config.guidance.stopped_speed
        else:
            v_des, dtheta = cmd.v_desired, cmd.dtheta
            if decision is not None:
                v_des *= decision.speed_scale
                v_des, dtheta = self._look_around(t, decision.mode, v_des, dtheta, bool(log.fix_accepted))
                if decision.mode == "stop" and self.defences.guard.gave_up(t) and not self.look.busy:
                    self.status = "safe_stop"
                    self.defences.events.append(DefenceEvent(t, "safe_stop", "integrity: gave up, stopped safely"))
            if cmd.done:
                self.status, self.done = "goal", True
        log.events = tuple(self.defences.events)
        wheels = self.wheels(v_des, dtheta)
        self._last_v_des = v_des
        log.timings["guidance"] = time.perf_counter() - t2
        log.command, log.wheel_speeds, log.applied = cmd, wheels, (float(v_des), float(dtheta))
        self.last = log
        return wheels

    def _look_around(self, t: float, mode: str, v_des: float, dtheta: float, accepted: bool) -> tuple[float, float]:
        """The fail-safe's command: stopped, standing, then turning in place once round until a fix is
        accepted; resumed or found mid-turn, turning back first (:mod:`secnav.guidance.look_around`)."""
        stopped = mode == "stop"
        state = self.estimator.state
        looks = self.look.looks
        turn = self.look(t, self.defences.guard.stopped_since if stopped else None, float(state[2]), accepted)
        if self.look.looks > looks:
            self.defences.looked_around(t)
        if stopped:
            # Braking first: the turn waits for the rover to stand (LookAroundConfig.after_s covers it).
            standing = abs(float(state[3])) < self.config.guidance.stopped_speed
            return 0.0, (turn if turn is not None and standing else 0.0)
        return (0.0, turn) if turn is not None else (v_des, dtheta)

    def _integrity(self, t: float, log: TickLog) -> Any:
        """This tick's protection level and alert limit (always), and the fail-safe's decision (when it is on)."""
        state = self.estimator.state
        log.hpl = self.defences.protection_level(self.estimator.covariance, state[:2])
        half = self.config.defences.integrity_config.half_width_m
        log.alert_limit = float(self.geometry.signed_distance(state[:2])) - half
        decision = self.defences.decide(t, log.hpl, log.alert_limit, float(state[3]), self.limits.d)
        if decision is not None:
            log.speed_scale, log.integrity_mode = decision.speed_scale, decision.mode
        return decision

    def _defend(
        self,
        t: float,
        observation: Mapping[str, Any],
        log: TickLog,
        fix: tuple[tuple[float, float], np.ndarray, float | None, float | None] | None,
        prior: np.ndarray,
        prior_cov: np.ndarray,
    ) -> tuple[Any, tuple[LandmarkMeasurement, ...]]:
        """RAIM's outcome, the monitor, and the fix again without the landmarks it excluded. Returns the fix to
        correct with (or None) and, for ``ekf-landmarks``, its landmarks."""
        d = self.defences
        scaled = d.scale is not None and d.rescale(
            t, prior, self._unbiased(self._ranged(observation, log), observation, log)
        )
        if not scaled:
            outcome, raim_excluded = self._raim_outcome(observation, log)
            pairs = self._pairs(observation, log) if fix is not None else []
        else:
            # The range scale is re-calibrated: the fix step again on every identified landmark's corrected
            # range and bearing (as in the monitor's re-fix below, the heading then takes every bearing, a box
            # cut by the image border included).
            keep = [p for p in d.recalibrate(self._ranged(observation, log)) if p[0].id not in d.excluded]
            refix, heading, heading_sigma = self._identifier.fix_from_landmarks(keep, tuple(prior[:3]))
            outcome = getattr(refix, "raim", None)
            raim_excluded = (outcome.excluded,) if outcome is not None and outcome.excluded is not None else ()
            if isinstance(refix, Fix):
                fix = (refix.position, np.asarray(refix.covariance), heading, heading_sigma)
                pairs = [p for p in keep if p[0].id in refix.landmarks]
            else:
                fix, pairs = None, []
        d.raim(t, outcome)
        if d.watch(t, prior, prior_cov, self._unbiased(pairs, observation, log), raim_excluded):
            keep = [p for p in pairs if p[0].id not in d.excluded]
            refix, heading, heading_sigma = self._identifier.fix_from_landmarks(keep, tuple(prior[:3]))
            if isinstance(refix, Fix):
                fix = (refix.position, np.asarray(refix.covariance), heading, heading_sigma)
                pairs = [p for p in keep if p[0].id in refix.landmarks]
            else:
                fix, pairs = None, []
        d.fix_landmarks(len(pairs) if fix is not None else 0)
        landmarks = ()
        if fix is not None and self.config.approach == "ekf-landmarks":
            landmarks = tuple(
                LandmarkMeasurement(lm.position, rb.range_m, rb.bearing_rad, rb.sigma_m) for lm, rb in pairs
            )
        return fix, landmarks

    def _raim_outcome(self, observation: Mapping[str, Any], log: TickLog) -> tuple[Any, tuple[str, ...]]:
        """The snapshot test's outcome on this capture and the landmark it excluded (if any)."""
        if log.result is not None:
            outcome = getattr(log.result.fix, "raim", None)
        elif "fix_raim" in observation:
            outcome = _raim_from_observation(observation)
        else:
            outcome = None
        if outcome is None or outcome.excluded is None:
            return outcome, ()
        if log.result is None:
            idx = int(observation["fix_raim_excluded"])
            name = self._map[idx].id if 0 <= idx < len(self._map) else None
            outcome = dataclasses.replace(outcome, excluded=name)
        return outcome, ((outcome.excluded,) if outcome.excluded is not None else ())

    def _unbiased(
        self, pairs: list[tuple[LandmarkRef, RangeBearing]], observation: Mapping[str, Any], log: TickLog
    ) -> list[tuple[LandmarkRef, RangeBearing]]:
        """The pairs whose bearing is unbiased, for the monitor: in rendered perception a box cut by the image's
        side border has its bearing pulled towards the image (LanBLoc leaves it out of the heading too)."""
        if log.result is None:
            return pairs  # the sensor model's boxes are never cut
        width = np.asarray(observation["left"]).shape[1]
        cut = {o.landmark_id for o in log.result.observations if cut_by_side_border(o.detection.box, width)}
        return [p for p in pairs if p[0].id not in cut]

    def _ranged(self, observation: Mapping[str, Any], log: TickLog) -> list[tuple[LandmarkRef, RangeBearing]]:
        """Every landmark identified and ranged this frame, whether the fix used it or not."""
        return self._measured(observation, log, used_only=False)

    def _pairs(self, observation: Mapping[str, Any], log: TickLog) -> list[tuple[LandmarkRef, RangeBearing]]:
        """The landmarks this frame's fix used, with their measurements."""
        return self._measured(observation, log, used_only=True)

    def _measured(
        self, observation: Mapping[str, Any], log: TickLog, used_only: bool
    ) -> list[tuple[LandmarkRef, RangeBearing]]:
        """The identified and ranged landmarks of this frame (only those the fix used, with ``used_only``)."""
        if log.result is not None:
            return [
                (self._by_id[o.landmark_id], m)
                for o in log.result.observations
                if (o.used or not used_only)
                and o.landmark_id in self._by_id
                and isinstance(m := o.measurement, RangeBearing)
            ]
        return self._entries(observation, int(observation["lm_count" if used_only else "lm_ranged"]))

    def _entries(self, observation: Mapping[str, Any], n: int) -> list[tuple[LandmarkRef, RangeBearing]]:
        """The model sensor's first ``n`` per-landmark entries."""
        keys = ("lm_index", "lm_range_m", "lm_bearing_rad", "lm_sigma_m")
        idx, rng, brg, sig = (np.asarray(observation[k]) for k in keys)
        return [
            (self._map[int(idx[i])], RangeBearing(float(rng[i]), float(brg[i]), float(rng[i]), 0, float(sig[i])))
            for i in range(n)
        ]

    def _localize(
        self, observation: Mapping[str, Any], log: TickLog
    ) -> tuple[tuple[float, float], np.ndarray, float | None, float | None] | None:
        if self.localizer is not None:
            x, y, theta, _ = self.estimator.state
            result = self.localizer(observation["left"], observation["right"], prior=(x, y, theta))
            log.result = result
            for k, v in result.timings.items():
                if k != "total":
                    log.timings[k] = v
            if not isinstance(result.fix, Fix):
                return None
            return result.fix.position, np.asarray(result.fix.covariance), result.heading, result.heading_sigma
        if "fix_ok" not in observation:
            raise ValueError("no localizer and no sensor-model fix in the observation (perception 'model' env?)")
        if not bool(observation["fix_ok"]):
            return None
        xy = tuple(float(v) for v in observation["fix_xy"])
        heading = float(observation["fix_heading"])
        hs = float(observation["fix_heading_sigma"])
        return (
            xy,
            np.asarray(observation["fix_cov"], dtype=float),
            (None if math.isnan(heading) else heading),
            (None if math.isnan(hs) else hs),
        )

    def _landmarks(self, observation: Mapping[str, Any], log: TickLog) -> tuple[LandmarkMeasurement, ...]:
        """The landmarks this frame's fix used, with range and bearing from the reference point, against the map."""
        if log.result is not None:  # rendered: the navigator's own LanBLoc result
            return tuple(
                LandmarkMeasurement(self._map_xy[o.landmark_id], m.range_m, m.bearing_rad, m.sigma_m)
                for o in log.result.observations
                if o.used and o.landmark_id is not None and isinstance(m := o.measurement, RangeBearing)
            )
        n = int(observation["lm_count"])  # model: the sensor's padded per-landmark entries
        keys = ("lm_index", "lm_range_m", "lm_bearing_rad", "lm_sigma_m")
        idx, rng, brg, sig = (np.asarray(observation[k]) for k in keys)
        return tuple(
            LandmarkMeasurement(self._map[int(idx[i])].position, float(rng[i]), float(brg[i]), float(sig[i]))
            for i in range(n)
        )


def _raim_from_observation(observation: Mapping[str, Any]) -> Any:
    """The model sensor's RAIM entries as a RaimOutcome (None: untested); the excluded index is resolved later."""
    code = int(observation["fix_raim"])
    if code == 0:
        return None
    chi2, dof, thr = (float(observation[k]) for k in ("fix_raim_chi2", "fix_raim_dof", "fix_raim_threshold"))
    excluded = "?" if code == 2 else None
    return RaimOutcome(chi2, int(dof), thr, code >= 2, excluded, code == 3)
