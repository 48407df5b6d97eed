"""Look around: while the integrity fail-safe holds the rover stopped, turn it in place once round.

A stopped rover sees the same view frame after frame. When that view is what stopped it (one three-landmark
fix far off along its weak direction, refused by the gate, its innovation in the protection level; then RAIM
flagging every later fix of the same three landmarks), standing still never brings the accepted fix that would
clear it, and the episode ends ``safe_stop`` with an estimate that was right all along (pc2-p4 and pc2-p5,
rendered, docs/integrity.md). A differential-drive rover can turn on the spot: its position, which is all the
corridor and the protection level are about, does not change, and other landmarks come into view. Their fixes
decide: accepted, the refusal is cleared and the fail-safe resumes; refused while they agree with each other,
the estimator re-initialises and the separation keeps the rover stopped (section 3 of docs/integrity.md), so
the look-around never vouches for the estimate itself.

When the fail-safe resumes mid-turn, the rover first turns back to the heading it stopped with (the path's
direction there), so that guidance does not start with a heading error of up to half a turn. Pure state
machine: heading and time in, a heading change per tick out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from secnav.estimation.motion import wrap_angle


@dataclass(frozen=True)
class LookAroundConfig:
    """When and how fast the stopped rover turns (docs/integrity.md, section 4)."""

    enabled: bool = True
    after_s: float = 2.0  # stopped this long first: ten frames of the standing view (capture at 5 Hz)
    rate_rad_s: float = 0.4  # half the battlefield rover's 0.8 rad/s: 0.08 rad (5 % of the hfov) per frame
    align_rad: float = 0.05  # the turn back ends within this of the heading the rover stopped with
    # A rover that cannot turn (stuck, a wheel blocked) ends its look-around after this many revolutions' time.
    timeout_factor: float = 2.0

    def __post_init__(self) -> None:
        if not self.after_s >= 0.0:
            raise ValueError(f"LookAroundConfig.after_s must be >= 0, got {self.after_s}")
        for name in ("rate_rad_s", "align_rad"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"LookAroundConfig.{name} must be > 0, got {getattr(self, name)}")
        if not self.timeout_factor >= 1.0:
            raise ValueError(f"LookAroundConfig.timeout_factor must be >= 1, got {self.timeout_factor}")

    @property
    def duration_s(self) -> float:
        """The longest a look-around lasts once stopped: the wait, then the turn (with its timeout)."""
        return self.after_s + self.timeout_factor * 2.0 * math.pi / self.rate_rad_s


class LookAround:
    """One episode's look-around. Call once per control tick with the fail-safe's state; ``None``: leave the
    command as it is, a float: the heading change (rad) to command this tick at zero speed."""

    def __init__(self, config: LookAroundConfig, dt: float, max_rate_rad_s: float) -> None:
        if not (dt > 0 and max_rate_rad_s > 0):
            raise ValueError(f"LookAround needs dt > 0 and max_rate_rad_s > 0, got {dt}, {max_rate_rad_s}")
        self.config, self.dt = config, dt
        self._step = min(config.rate_rad_s, max_rate_rad_s) * dt
        self.looks = 0  # look-arounds started
        self._reset()

    def _reset(self) -> None:
        self._start_heading: float | None = None  # set while a look-around is under way or being undone
        self._started_t = 0.0
        self._prev = 0.0
        self._turned = 0.0
        self.finished = False  # the current stop's revolution is done (or timed out)

    def __call__(self, t: float, stopped_since: float | None, heading: float) -> float | None:
        """``stopped_since``: when the fail-safe stopped the rover (None: it is not stopped); ``heading``: the
        estimated heading (rad)."""
        c = self.config
        if not c.enabled:
            return None
        if stopped_since is None:
            if self._start_heading is None:
                self.finished = False
                return None
            err = float(wrap_angle(self._start_heading - heading))
            if abs(err) <= c.align_rad:
                self._reset()
                return None
            return math.copysign(min(self._step, abs(err)), err)
        if self.finished or t - stopped_since < c.after_s:
            return None
        if self._start_heading is None:
            self._start_heading, self._started_t, self._prev = float(heading), t, float(heading)
            self.looks += 1
        self._turned += abs(float(wrap_angle(heading - self._prev)))
        self._prev = float(heading)
        timeout = c.timeout_factor * 2.0 * math.pi / c.rate_rad_s
        if self._turned >= 2.0 * math.pi or t - self._started_t >= timeout:
            self.finished = True
            return None
        return self._step

    @property
    def busy(self) -> bool:
        """A look-around is under way for the current stop (waiting for it, or turning)."""
        return self.config.enabled and not self.finished
