"""The navigator's defences: which are on, and their state over an episode (docs/integrity.md).

Five defences, each switchable so that its value can be measured (``secnav run --defences``):

- ``raim``: LanBLoc's fix tested with a χ² over its range residuals, one faulty landmark excluded with ≥ 4
  landmarks, the fix flagged and not used with 3 (:mod:`secnav.perception.raim`; it runs where the fix is made:
  the navigator's LanBLoc in rendered perception, the sensor model in model perception);
- ``monitor``: a landmark whose innovations stay inconsistent while the others agree is declared moved and left
  out of every later fix (:mod:`secnav.estimation.landmark_monitor`; the navigator redoes the fix without it);
- ``gate``: the EKF's χ² gate (always on in approach ``ekf``) and its NIS, wired in: refused fixes are counted,
  and a streak of them is a detected fault whose size enters the protection level
  (:class:`secnav.estimation.integrity.FaultBias`);
- ``integrity``: the fail-safe on the horizontal protection level instead of the fixed ``max_fix_age_s`` timer
  (:mod:`secnav.estimation.integrity`);
- ``scale``: a common scale error on every range (a stereo rig off its baseline calibration), which none of the
  above can exclude, estimated from ranges and bearings together and, once declared, corrected on every range
  before the fix (:mod:`secnav.estimation.range_scale`; the navigator redoes the fix).

All off (the default) is the paper's navigator, byte for byte. :class:`DefenceState` is what the navigator keeps:
counters for ``summary.json`` and the events of each tick for the recording.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.special import chdtri

from secnav.estimation.integrity import FaultBias, GuardDecision, IntegrityConfig, IntegrityGuard, protection_level
from secnav.estimation.landmark_monitor import LandmarkMonitor, MonitorConfig, MonitoredLandmark
from secnav.estimation.range_scale import RangeScaleConfig, RangeScaleMonitor
from secnav.guidance.look_around import LookAroundConfig
from secnav.perception.identification import LanBLocConfig, LandmarkRef
from secnav.perception.raim import DEFAULT_RAIM_ALPHA, RaimOutcome
from secnav.perception.stereo import RangeBearing

if TYPE_CHECKING:
    from secnav.description.scenario import Scenario

DEFENCES = ("raim", "monitor", "gate", "integrity", "scale")


@dataclass(frozen=True)
class DefenceConfig:
    """Which defences are on, and their settings."""

    raim: bool = False
    monitor: bool = False
    gate: bool = False
    integrity: bool = False
    scale: bool = False
    raim_alpha: float = DEFAULT_RAIM_ALPHA
    monitor_config: MonitorConfig = field(default_factory=MonitorConfig)
    integrity_config: IntegrityConfig = field(default_factory=IntegrityConfig)
    scale_config: RangeScaleConfig = field(default_factory=RangeScaleConfig)
    # With ``integrity``: the stopped rover turns in place once round (secnav.guidance.look_around).
    look_around: LookAroundConfig = field(default_factory=LookAroundConfig)

    def __post_init__(self) -> None:
        if not 0.0 < self.raim_alpha < 1.0:
            raise ValueError(f"DefenceConfig.raim_alpha must be in (0, 1), got {self.raim_alpha}")

    @property
    def any(self) -> bool:
        return any(getattr(self, d) for d in DEFENCES)

    @property
    def enabled(self) -> tuple[str, ...]:
        return tuple(d for d in DEFENCES if getattr(self, d))

    @classmethod
    def parse(cls, text: str) -> DefenceConfig:
        """``off``, ``on`` (all five) or a comma list of :data:`DEFENCES`; ValueError naming the bad item."""
        t = text.strip().lower()
        if t in ("off", "none", ""):
            return cls()
        if t in ("on", "all"):
            return cls(**{d: True for d in DEFENCES})
        items = [s.strip() for s in t.split(",") if s.strip()]
        bad = [s for s in items if s not in DEFENCES]
        if bad:
            raise ValueError(f"unknown defence {bad[0]!r}: expected off, on or a comma list of {', '.join(DEFENCES)}")
        return cls(**{d: True for d in items})


@dataclass(frozen=True)
class DefenceEvent:
    """Something a defence did: ``kind`` is ``raim_exclusion``, ``raim_flag``, ``monitor_exclusion``,
    ``gate_fault``, ``reinit``, ``release``, ``slow_down``, ``stop``, ``look_around``, ``resume``, ``safe_stop``
    or ``scale_fault``; ``landmark`` the landmark concerned."""

    t: float
    kind: str
    text: str
    landmark: str | None = None
    position: tuple[float, float] | None = None


class DefenceState:
    """One episode's defences: monitor, guard, fault bias, range scale, counters, events. ``camera_xy_body``: the
    left camera's place on the body (where the stereo ranges start; the range scale acts from there)."""

    def __init__(
        self, config: DefenceConfig, landmarks: Sequence[LandmarkRef], camera_xy_body: tuple[float, float]
    ) -> None:
        self.config = config
        self._xy = {lm.id: lm.position for lm in landmarks}
        self.monitor = LandmarkMonitor(config.monitor_config) if config.monitor else None
        self.scale = RangeScaleMonitor(camera_xy_body, config.scale_config) if config.scale else None
        self.guard = IntegrityGuard(config.integrity_config) if config.integrity else None
        ic = config.integrity_config
        self.fault_bias = FaultBias(ic.gate_streak, ic.reinit_separation)
        self.k = ic.k
        self.counts = {
            "raim_tests": 0,
            "raim_detections": 0,
            "raim_exclusions": 0,
            "raim_flagged": 0,
            "monitor_exclusions": 0,
            "gate_rejections": 0,
            "gate_faults": 0,
            "scale_detections": 0,
            "separation_releases": 0,
            "look_arounds": 0,
        }
        self.exclusions: list[dict[str, Any]] = []  # monitor declarations: landmark, t_s
        self.events: list[DefenceEvent] = []  # this tick's, cleared by the navigator each tick
        self._gate_fault = False
        self.covariance_pl: float | None = None  # the last protection level's covariance part (k sigma_major)
        self._rebase = False  # a range scale was declared: the next fix replaces the estimate (take_rebase)
        self._fix_check: tuple[RaimOutcome | None, int] = (None, 0)  # this capture's RAIM outcome, fix landmarks
        # The whitened innovations of the fixes in a row that could confirm a re-initialisation.
        self._confirming: list[np.ndarray] = []
        self._scale_frames_at_reinit = 0

    # -- per capture -------------------------------------------------------------------------------------------
    def raim(self, t: float, outcome: RaimOutcome | None) -> None:
        self._fix_check = (outcome, 0)
        if outcome is None or not self.config.raim:
            return
        self.counts["raim_tests"] += 1
        if not outcome.detected:
            return
        self.counts["raim_detections"] += 1
        if outcome.excluded is not None:
            self.counts["raim_exclusions"] += 1
            text = f"RAIM: chi2 {outcome.chi2:.1f} >= {outcome.threshold:.1f}; excluded {outcome.excluded}"
            self._event(t, "raim_exclusion", text, outcome.excluded)
        else:
            self.counts["raim_flagged"] += 1
            self._event(t, "raim_flag", f"RAIM: fix inconsistent (chi2 {outcome.chi2:.1f}), flagged, not used")

    def watch(
        self,
        t: float,
        state: np.ndarray,
        covariance: np.ndarray,
        pairs: Sequence[tuple[LandmarkRef, RangeBearing]],
        raim_excluded: Sequence[str],
    ) -> bool:
        """Feed the monitor one capture (the prior ``state`` starts its fits; ``covariance`` is not needed: it tests
        each landmark against the others); True if a used landmark is excluded now."""
        if self.monitor is None:
            return False
        lms = [MonitoredLandmark(lm.id, lm.position, rb.range_m, rb.bearing_rad, rb.sigma_m) for lm, rb in pairs]
        for d in self.monitor.update(t, state, lms, raim_excluded):
            self.counts["monitor_exclusions"] += 1
            self.exclusions.append({"landmark": d.id, "t_s": round(d.t, 3)})
            text = f"monitor: {d.id} declared moved (window chi2 {d.statistic:.1f} >= {d.threshold:.1f}, {d.frames})"
            self._event(t, "monitor_exclusion", text, d.id)
        return any(lm.id in self.monitor.excluded for lm, _ in pairs)

    def rescale(self, t: float, state: np.ndarray, pairs: Sequence[tuple[LandmarkRef, RangeBearing]]) -> bool:
        """Feed the range-scale monitor one capture's identified and ranged landmarks (as measured; ``state`` the
        prior, which starts the fit); True once a scale error is declared (then :meth:`recalibrate` the ranges)."""
        if self.scale is None:
            return False
        lms = [MonitoredLandmark(lm.id, lm.position, rb.range_m, rb.bearing_rad, rb.sigma_m) for lm, rb in pairs]
        d = self.scale.update(t, state, lms)
        if d is not None:
            self.counts["scale_detections"] += 1
            self._rebase = True
            text = (
                f"range scale: every range x{d.scale:.4f} (baseline x{1 / d.scale:.4f} its calibration, "
                f"SE {d.log_scale_se:.4f} from {d.frames} frames); ranges re-calibrated"
            )
            self._event(t, "scale_fault", text)
        return self.scale.declared is not None

    def take_rebase(self) -> bool:
        """True once after a range-scale declaration: the estimate rests on fixes made with the wrong scale, so
        the next (re-calibrated) fix replaces its position (the estimators' ``rebase``)."""
        rebase, self._rebase = self._rebase, False
        return rebase

    def recalibrate(self, pairs: Sequence[tuple[LandmarkRef, RangeBearing]]) -> list[tuple[LandmarkRef, RangeBearing]]:
        """The pairs as a rig at the estimated range scale measures them: range and bearing moved along the camera
        ray by ``1/k``, the range's sigma divided by ``k`` (it is relative to the range)."""
        if self.scale is None:
            return list(pairs)
        k = self.scale.scale
        out = []
        for lm, rb in pairs:
            r, b = self.scale.correct(rb.range_m, rb.bearing_rad)
            out.append((lm, dataclasses.replace(rb, range_m=r, bearing_rad=b, sigma_m=rb.sigma_m / k)))
        return out

    def fix_landmarks(self, n: int) -> None:
        """How many landmarks this capture's fix (the one the estimator gets) was made from."""
        self._fix_check = (self._fix_check[0], int(n))

    @property
    def excluded(self) -> frozenset[str]:
        return self.monitor.excluded if self.monitor is not None else frozenset()

    def gate(
        self,
        t: float,
        accepted: bool,
        innovation_m: float,
        reinitialised: bool = False,
        prior: Any = None,
        whitened: np.ndarray | None = None,
    ) -> None:
        """A fix the estimator's χ² gate took or refused (``innovation_m``: fix − prior position, metres;
        ``whitened``: that innovation whitened by its covariance, ``L⁻¹ y`` with ``L Lᵀ = P_xy + R``, so that
        ``|w|²`` is its 2-D NIS); ``reinitialised``: the estimator adopted it after a run of refusals (it reports
        that as accepted), leaving the estimate ``prior``."""
        if not self.config.gate:
            return
        self.counts["gate_rejections"] += int(not accepted and not reinitialised)
        self.fault_bias.update(accepted, innovation_m, reinitialised, prior)
        fault = self.fault_bias.fault
        if fault and not self._gate_fault:
            self.counts["gate_faults"] += 1
            self._event(
                t,
                "gate_fault",
                f"EKF gate: {self.fault_bias.gate_streak} fixes refused in a row, innovation {innovation_m:.2f} m",
            )
        if reinitialised:
            kept = " (kept in the protection level)" if self.fault_bias.reinit_separation else ""
            self._event(t, "reinit", f"EKF re-initialised to the fix: {innovation_m:.2f} m jump{kept}")
            self._confirming.clear()
            self._scale_frames_at_reinit = self.scale.frames_used if self.scale is not None else 0
        elif self.fault_bias.abandoned_xy is not None:
            self._confirm(t, accepted, whitened)
        self._gate_fault = fault

    def _confirm(self, t: float, accepted: bool, whitened: np.ndarray | None) -> None:
        """After a re-initialisation, count the fixes that exclude its other hypothesis (the fixes are faulty and
        the abandoned estimate right), and release the separation after ``release_fixes`` in a row: each accepted,
        from >= ``release_landmarks`` landmarks that RAIM found consistent (a single faulty landmark would show),
        the range scale monitored since (a common-mode scale error would show), no landmark suspected, and the
        filter consistent with them: their summed NIS below ``chi2.ppf(0.999, 2 n)`` and their mean whitened
        innovation unbiased, ``n |w̄|² < chi2.ppf(0.999, 2)`` (odometry that lies while the rover drives keeps the
        innovations on one side). Odometry that lies only while the wheels turn is not seen by fixes taken standing
        still: on a slip patch releases there let the error above the protection level (docs/integrity.md,
        section 3)."""
        ic = self.config.integrity_config
        if ic.release_fixes == 0 or not (self.config.raim and self.config.scale):
            return
        outcome, n_landmarks = self._fix_check
        scale = self.scale
        lam, _, m = scale.estimate()
        scale_clear = scale.declared is not None or not (m and abs(lam) >= scale.config.min_error)
        watched = scale.frames_used - self._scale_frames_at_reinit >= scale.config.min_frames
        suspect = self.monitor is not None and self.monitor.suspect_offset_m() > 0.0
        good = accepted and outcome is not None and not outcome.detected and n_landmarks >= ic.release_landmarks
        if good and not suspect and whitened is not None and bool(np.all(np.isfinite(whitened))):
            self._confirming.append(np.asarray(whitened, dtype=float))
        else:
            self._confirming.clear()
        recent = self._confirming[-ic.release_fixes :]
        consistent = False
        if len(recent) >= ic.release_fixes:
            w = np.array(recent)
            n = len(w)
            scatter = float(np.sum(w * w)) < float(chdtri(2 * n, 1e-3))
            bias = n * float(np.sum(w.mean(axis=0) ** 2)) < float(chdtri(2, 1e-3))
            consistent = scatter and bias
        if consistent and watched and scale_clear:
            self.fault_bias.release()
            self.counts["separation_releases"] += 1
            self._confirming.clear()
            self._event(
                t,
                "release",
                f"re-initialisation confirmed by {ic.release_fixes} consistent fixes from >= {ic.release_landmarks} "
                "landmarks with the range scale monitored: the abandoned estimate is dropped from the protection level",
            )

    # -- per tick ----------------------------------------------------------------------------------------------
    def moved(self, delta_xy: np.ndarray) -> None:
        """The estimate's odometry motion this tick (the abandoned estimate of a re-initialisation follows it)."""
        self.fault_bias.move(delta_xy)

    def protection_level(self, covariance: np.ndarray, estimate_xy: np.ndarray) -> float:
        ic = self.config.integrity_config
        # A landmark the monitor suspects but has not declared is left out of the bound: its full offset (what
        # suspect_offset_m gives) overstates its pull on the fix several times and stopped clean-looking runs.
        bias = self.fault_bias.bias_m(estimate_xy) if self.config.gate else 0.0
        P = np.asarray(covariance, dtype=float)[:2, :2] * ic.covariance_inflation
        self.covariance_pl = protection_level(P, self.k)  # the part the guard extrapolates (IntegrityGuard)
        return protection_level(P, self.k, bias)

    def decide(self, t: float, hpl: float, alert_limit: float, speed: float, decel: float) -> GuardDecision | None:
        if self.guard is None:
            return None
        g = self.guard
        before = (g.slowdowns, g.stops, g.resumes)
        d = g(t, hpl, alert_limit, speed, decel, self.covariance_pl)
        what = f"HPL {hpl:.2f} m, at stop {d.hpl_at_stop_m:.2f} m, alert limit {alert_limit:.2f} m"
        if g.slowdowns > before[0]:
            self._event(t, "slow_down", f"integrity: slowing down ({what})")
        if g.stops > before[1]:
            self._event(t, "stop", f"integrity: stopping inside the corridor ({what})")
        if g.resumes > before[2]:
            self._event(t, "resume", f"integrity: resuming ({what})")
        return d

    def looked_around(self, t: float) -> None:
        """The stopped rover began to turn in place (:mod:`secnav.guidance.look_around`)."""
        self.counts["look_arounds"] += 1
        self._event(t, "look_around", "integrity: still stopped, turning in place to look for other landmarks")

    def _event(self, t: float, kind: str, text: str, landmark: str | None = None) -> None:
        pos = self._xy.get(landmark) if landmark is not None else None
        self.events.append(DefenceEvent(t, kind, text, landmark, pos))

    def summary(self, availability: float | None = None) -> dict[str, Any]:
        """The ``defences`` object of ``summary.json``."""
        g = self.guard
        out: dict[str, Any] = {"enabled": list(self.config.enabled), **self.counts}
        out["excluded_landmarks"] = list(self.exclusions)
        out["slowdowns"] = g.slowdowns if g is not None else 0
        out["stops"] = g.stops if g is not None else 0
        out["resumes"] = g.resumes if g is not None else 0
        if self.scale is not None:
            lam, se, m = self.scale.estimate()
            out["range_scale"] = {
                "declared_t_s": None if self.scale.declared is None else round(self.scale.declared.t, 3),
                "applied": self.scale.scale,
                "estimate": math.exp(lam) if m else None,
                "log_se": se if m else None,
                "max_abs_log": self.scale.max_abs_log_scale,
                "frames_used": self.scale.frames_used,
                "frames_rejected": self.scale.frames_rejected,
            }
        return out


def innovation_length(xy: Sequence[float], prior: Sequence[float]) -> float:
    return math.hypot(float(xy[0]) - float(prior[0]), float(xy[1]) - float(prior[1]))


def whitened_innovation(
    xy: Sequence[float], prior: Sequence[float], prior_cov: np.ndarray, fix_cov: np.ndarray
) -> np.ndarray | None:
    """The fix's innovation against the prior position whitened by ``P_xy + R``: ``L⁻¹ (xy − prior)`` with
    ``L Lᵀ = P_xy + R`` (its squared length is the fix's NIS); None when that covariance is not positive
    definite."""
    S = np.asarray(prior_cov, dtype=float)[:2, :2] + np.asarray(fix_cov, dtype=float)
    try:
        L = np.linalg.cholesky(0.5 * (S + S.T))
    except np.linalg.LinAlgError:
        return None
    y = np.array([float(xy[0]) - float(prior[0]), float(xy[1]) - float(prior[1])])
    return np.linalg.solve(L, y)


def lanbloc_config(scenario: Scenario, defences: DefenceConfig, fix_method: str = "trilateration") -> LanBLocConfig:
    """LanBLoc's settings for the scenario's camera (the default), with RAIM on when the defence is, and the fix
    method (:data:`secnav.perception.identification.FIX_METHODS`)."""
    base = dataclasses.replace(LanBLocConfig.for_detection_range(scenario.camera.max_range_m), fix_method=fix_method)
    return dataclasses.replace(base, raim_alpha=defences.raim_alpha) if defences.raim else base
