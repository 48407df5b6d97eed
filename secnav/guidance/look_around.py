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

The turn ends early where it found what it looked for: once a fix is accepted mid-turn (the refusal cleared,
or a re-initialisation taken), the rover turns back to the heading it stopped with, the path's direction there,
and stands; the fail-safe decides from there. Turning on would take the view away from the landmarks whose fixes
a re-initialisation needs to be released: under ``kidnap=5`` the full turn ended 3 of 10 trials ``safe_stop``
that had reached the goal. That holds for a stop whose standing view gave no accepted fix. Where fixes were
accepted while it stood (a stop on the protection level alone: few, far landmarks whose fixes pass the gate but
keep the bound above the alert limit, as at the start of generator seed 71's class-1 paths), another accepted fix
is no news, and the turn goes on round, so that nearer landmarks can bring the bound down. When the fail-safe
resumes mid-turn, the rover turns back first as well, so that guidance does not start with a heading error of up
to half a turn. Pure state machine: time, heading and the estimator's verdict in, a heading change per tick out.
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
    # A rover that cannot turn (stuck, a wheel blocked) ends its look-around after this many revolutions' time
    # of turning.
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
        """The longest a look-around turns once stopped: the wait, then the turn (with its timeout)."""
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
        self._prev = 0.0
        self._turned = 0.0
        self._turning_s = 0.0
        self._returning = False  # a fix was accepted mid-turn, or the fail-safe resumed: turning back
        self._accepted_standing = False  # a fix was accepted while this stop stood, before the turn
        self.finished = False  # the current stop's look-around is over

    def __call__(self, t: float, stopped_since: float | None, heading: float, accepted: bool = False) -> float | None:
        """``stopped_since``: when the fail-safe stopped the rover (None: it is not stopped); ``heading``: the
        estimated heading (rad); ``accepted``: the estimator accepted a fix this tick."""
        c = self.config
        if not c.enabled:
            return None
        if self._start_heading is not None and accepted and not self._accepted_standing:
            # Found: a view that gives accepted fixes (the refusal is cleared, or a re-initialisation taken).
            # Back to the stop heading, where the path goes: the fail-safe decides from there.
            self._returning = True
        if stopped_since is None or self._returning:
            if self._start_heading is None:  # not stopped (a return always has its start heading)
                self.finished = self._accepted_standing = False
                return None
            err = float(wrap_angle(self._start_heading - heading))
            if abs(err) <= c.align_rad:
                self._reset()
                self.finished = stopped_since is not None
                return None
            return math.copysign(min(self._step, abs(err)), err)
        if self.finished or t - stopped_since < c.after_s:
            self._accepted_standing = self._accepted_standing or accepted
            return None
        if self._start_heading is None:
            self._start_heading, self._prev = float(heading), float(heading)
            self.looks += 1
        self._turned += abs(float(wrap_angle(heading - self._prev)))
        self._prev = float(heading)
        if self._turned >= 2.0 * math.pi or self._turning_s >= c.timeout_factor * 2.0 * math.pi / c.rate_rad_s:
            self.finished = True
            return None
        self._turning_s += self.dt
        return self._step

    @property
    def busy(self) -> bool:
        """A look-around is under way for the current stop (waiting for it, or turning)."""
        return self.config.enabled and not self.finished
