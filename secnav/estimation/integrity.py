"""Integrity: a horizontal protection level from the filter, and the fail-safe that drives on it.

Protection level (HPL)
----------------------
As in SBAS/ARAIM, the fault-free protection level is a multiple of the error ellipse's semi-major axis::

    HPL = k · sqrt(λ_max(P_xy)) + b_fault

``P_xy`` the estimator's 2 x 2 position covariance (``covariance_inflation`` x it), ``k`` from the integrity risk
allotted to one epoch: for a 2-D Gaussian error the probability that it exceeds ``k σ_major`` is at most
``exp(−k²/2)`` (exact for a circular error, a bound for an elongated one), so ``k = sqrt(−2 ln IR)``;
``IR = 1e-7`` gives ``k = 5.68`` (:func:`k_factor`). ``b_fault`` is the bound on a detected but not yet
excluded fault (:class:`FaultBias`): the innovation of a fix the EKF's χ² gate refuses (the filter or the fix is
off by about that much, and the covariance does not know which), and after a re-initialisation the separation
between the abandoned estimate and the adopted fix.

What the numbers mean: the bound holds if the filter's covariance is honest (the error Gaussian with that
covariance). A Monte Carlo of ``N`` epochs can only show a misleading-information rate down to about ``3/N``
(zero events, 95 %), so the 1e-7 is an analytic claim resting on that model; docs/integrity.md says which
figures the experiments measure and which they cannot.

Alert limit and fail-safe
-------------------------
The alert limit is how far the estimate may be off before the rover could be outside the corridor: ``AL =``
distance from the estimate to the corridor's edge − the rover's half width. :class:`IntegrityGuard` compares
the HPL the rover would have once stopped (``HPL + rate · v/d``, the HPL's recent growth rate over the time
braking takes) with it:

- below ``slow_fraction · AL``: full speed;
- between that and ``stop_fraction · AL``: the speed falls linearly to ``min_speed_fraction`` (a slower rover
  travels less per unit of heading error, and stops sooner);
- at ``stop_fraction · AL``: stop (the stop is commanded while the guarantee still holds); it resumes when the
  HPL falls below ``resume_fraction · AL`` (fixes came back) and gives up after ``stop_wait_s`` stopped: the
  episode ends ``safe_stop``.

So a stretch without landmarks is driven through as long as odometry keeps the HPL inside the corridor; no timer.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def k_factor(integrity_risk: float) -> float:
    """``sqrt(−2 ln IR)``: the multiple of σ_major a 2-D Gaussian error exceeds with probability ≤ IR."""
    if not 0.0 < integrity_risk < 1.0:
        raise ValueError(f"integrity_risk must be in (0, 1), got {integrity_risk}")
    return math.sqrt(-2.0 * math.log(integrity_risk))


def sigma_major(P_xy: np.ndarray) -> float:
    """The error ellipse's semi-major axis, sqrt of the largest eigenvalue of the 2 x 2 covariance."""
    P = np.asarray(P_xy, dtype=float)[:2, :2]
    return math.sqrt(max(float(np.linalg.eigvalsh(0.5 * (P + P.T))[-1]), 0.0))


def protection_level(P_xy: np.ndarray, k: float, fault_bias_m: float = 0.0) -> float:
    """``HPL = k σ_major + b_fault`` (module docstring)."""
    return k * sigma_major(P_xy) + max(float(fault_bias_m), 0.0)


@dataclass(frozen=True)
class IntegrityConfig:
    """The integrity fail-safe's choices (docs/integrity.md)."""

    integrity_risk: float = 1e-7  # per epoch, fault-free: k = sqrt(-2 ln 1e-7) = 5.68
    covariance_inflation: float = 1.0  # P_xy x this in the HPL (1: the filter's covariance as it is)
    half_width_m: float = 0.4  # the battlefield rover: 0.8 m across the wheels
    slow_fraction: float = 0.5
    stop_fraction: float = 0.9
    resume_fraction: float = 0.5
    min_speed_fraction: float = 0.3
    stop_wait_s: float = 20.0  # stopped this long without the HPL recovering: the episode ends "safe_stop"
    rate_time_constant_s: float = 2.0  # smoothing of the HPL's growth rate
    gate_streak: int = 3  # refused fixes in a row before they are declared a fault (gate_faults, an alarm)
    reinit_separation: bool = True  # a re-initialisation's jump stays in the HPL (FaultBias); False: trusted at once
    # The separation is released after this many accepted fixes in a row, each from >= release_landmarks landmarks
    # that RAIM found consistent, with the range scale monitored (the raim and scale defences on; docs/integrity.md,
    # section 3); 0: never released.
    release_fixes: int = 10
    release_landmarks: int = 4

    def __post_init__(self) -> None:
        k_factor(self.integrity_risk)  # validates
        if not self.covariance_inflation >= 1.0:
            raise ValueError(f"IntegrityConfig.covariance_inflation must be >= 1, got {self.covariance_inflation}")
        if not 0 < self.slow_fraction < self.stop_fraction <= 1.0:
            raise ValueError("IntegrityConfig: need 0 < slow_fraction < stop_fraction <= 1")
        if not 0 < self.resume_fraction <= self.stop_fraction:
            raise ValueError("IntegrityConfig: need 0 < resume_fraction <= stop_fraction")
        if not 0 < self.min_speed_fraction <= 1:
            raise ValueError(f"IntegrityConfig.min_speed_fraction must be in (0, 1], got {self.min_speed_fraction}")
        for name in ("half_width_m", "stop_wait_s", "rate_time_constant_s"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"IntegrityConfig.{name} must be >= 0, got {getattr(self, name)}")
        if self.gate_streak < 1:
            raise ValueError(f"IntegrityConfig.gate_streak must be >= 1, got {self.gate_streak}")
        if self.release_fixes < 0:
            raise ValueError(f"IntegrityConfig.release_fixes must be >= 0, got {self.release_fixes}")
        if self.release_landmarks < 4:
            n = self.release_landmarks
            raise ValueError(f"IntegrityConfig.release_landmarks must be >= 4 (RAIM can exclude), got {n}")

    @property
    def k(self) -> float:
        return k_factor(self.integrity_risk)


@dataclass(frozen=True)
class GuardDecision:
    """One tick's fail-safe decision: speed factor (0 = stop), mode, and the numbers behind it."""

    speed_scale: float
    mode: str  # "nominal" | "slow" | "stop"
    hpl_m: float
    alert_limit_m: float
    hpl_at_stop_m: float


class IntegrityGuard:
    """The fail-safe state machine over an episode (module docstring); counts its slow-downs and stops."""

    def __init__(self, config: IntegrityConfig | None = None) -> None:
        self.config = config or IntegrityConfig()
        self.mode = "nominal"
        self.slowdowns = 0
        self.stops = 0
        self.resumes = 0
        self.stopped_since: float | None = None
        self._last: tuple[float, float] | None = None
        self._rate = 0.0

    def __call__(
        self, t: float, hpl: float, alert_limit: float, speed: float, decel: float, trend_hpl: float | None = None
    ) -> GuardDecision:
        """``speed`` the estimated speed (m/s), ``decel`` the deceleration limit (m/s²); ``trend_hpl`` the part of
        ``hpl`` whose growth is extrapolated over the braking time (default all of it). The navigator gives the
        covariance's part: the fault bias is a step (a refused fix's innovation, a separation), not a trend, and
        extrapolating its 0.1 s jump stopped clean runs on a single refused fix."""
        c = self.config
        trend = hpl if trend_hpl is None else trend_hpl
        if self._last is not None and t > self._last[0]:
            dt = t - self._last[0]
            a = dt / (dt + c.rate_time_constant_s) if c.rate_time_constant_s > 0 else 1.0
            self._rate += a * ((trend - self._last[1]) / dt - self._rate)
        self._last = (t, trend)
        at_stop = hpl + max(self._rate, 0.0) * max(speed, 0.0) / max(decel, 1e-6)
        ratio = at_stop / alert_limit if alert_limit > 0 else math.inf
        if self.mode == "stop":
            resume = ratio <= c.resume_fraction
            mode = "nominal" if resume else "stop"
            if resume:
                self.resumes += 1
                self.stopped_since = None
        elif ratio >= c.stop_fraction:
            mode = "stop"
            self.stops += 1
            self.stopped_since = t
        elif ratio > c.slow_fraction:
            mode = "slow"
            self.slowdowns += int(self.mode != "slow")
        else:
            mode = "nominal"
        self.mode = mode
        if mode == "stop":
            scale = 0.0
        elif mode == "slow":
            f = (ratio - c.slow_fraction) / (c.stop_fraction - c.slow_fraction)
            scale = 1.0 - f * (1.0 - c.min_speed_fraction)
        else:
            scale = 1.0
        return GuardDecision(scale, mode, hpl, alert_limit, at_stop)

    def gave_up(self, t: float) -> bool:
        """Stopped for ``stop_wait_s`` without the HPL recovering."""
        return self.stopped_since is not None and t - self.stopped_since >= self.config.stop_wait_s


class FaultBias:
    """``b_fault`` of the HPL from the χ² gate: the discrepancy between the filter and the fixes that its covariance
    does not explain.

    - **A refused fix** (from the first one, until a fix is accepted): its innovation length. The gate says the
      filter or the fix is off by about that much and the covariance cannot say which, so the bound must cover
      the fix being right. Waiting for a streak of ``gate_streak`` refusals before counting it (the first version)
      let a kidnapped rover report a 0.3 m HPL with a 5 m error for the streak's 0.4 s: hazardously misleading
      epochs. ``gate_streak`` now only decides when the discrepancy is declared a fault (``gate_faults``, an
      alarm): a single refusal costs at most one capture interval of a larger HPL.
    - **A re-initialisation** (the estimator adopted a fix after a run of agreeing refusals): the separation
      between the estimate and the abandoned one, which odometry carries along (:meth:`move`), for the rest of
      the episode when ``reinit_separation``. Solution separation as in ARAIM: the navigator chose one of two
      hypotheses (the filter drifted, or the fixes are faulty: a range bias on every landmark, a landmark moved)
      without excluding the other, and a common-mode fix fault cannot be excluded later by fixes that share it,
      so the bound covers both. The separation is the current one, not the jump: the filter goes on fusing the
      faulty fixes after the jump and moves further from the abandoned estimate (with every fix 3 m off, a 2.6 m
      jump became 3.0 m, and the jump alone left hazardously misleading epochs). Without it the re-initialised
      estimate was trusted at once, and under a stereo baseline error the adopted fix was itself 3 m off with a
      1.4-2.4 m HPL (hazardously misleading epochs,
      docs/integrity.md). The cost: after a re-initialisation the rover stops unless the separation fits the
      corridor.
    """

    def __init__(self, gate_streak: int, reinit_separation: bool = True) -> None:
        self.gate_streak = gate_streak
        self.reinit_separation = reinit_separation
        self._streak: list[float] = []
        self.abandoned_xy: np.ndarray | None = None  # the estimate a re-initialisation left, moved by odometry

    def update(
        self, accepted: bool, innovation_m: float, reinitialised: bool = False, prior_xy: np.ndarray | None = None
    ) -> None:
        """One fix the gate took (``accepted``) or refused; ``reinitialised``: it was adopted after a run of
        refusals, leaving the estimate ``prior_xy``."""
        if reinitialised and self.reinit_separation and prior_xy is not None and self.abandoned_xy is None:
            self.abandoned_xy = np.array(prior_xy[:2], dtype=float)  # the first: the one before any fault was adopted
        if accepted or reinitialised:
            self._streak.clear()
        else:
            self._streak.append(float(innovation_m))

    def release(self) -> None:
        """Drop the separation: the faulty-fix hypothesis it covered is excluded (docs/integrity.md, section 3)."""
        self.abandoned_xy = None

    def move(self, delta_xy: np.ndarray) -> None:
        """The estimate's motion by odometry this tick: the abandoned estimate goes the same way."""
        if self.abandoned_xy is not None:
            self.abandoned_xy = self.abandoned_xy + np.asarray(delta_xy, dtype=float)[:2]

    @property
    def fault(self) -> bool:
        """A detected fault (an alarm): ``gate_streak`` refusals in a row."""
        return len(self._streak) >= self.gate_streak

    def bias_m(self, estimate_xy: np.ndarray) -> float:
        """``b_fault`` for the estimate at ``estimate_xy``: the latest refused innovation, or the separation from
        the abandoned estimate, whichever is larger."""
        refused = self._streak[-1] if self._streak else 0.0
        if self.abandoned_xy is None:
            return refused
        e = np.asarray(estimate_xy, dtype=float)[:2]
        return max(refused, float(np.hypot(*(e - self.abandoned_xy))))
