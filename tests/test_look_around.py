"""The stopped rover's look-around (secnav.guidance.look_around): a pure state machine, driven here by a heading
that integrates its own commands."""

from __future__ import annotations

import math

import pytest

from secnav.guidance.look_around import LookAround, LookAroundConfig

DT = 0.1


def _run(look: LookAround, ticks: int, stopped_since: float | None, t0: float, heading: float, turns: bool = True):
    """Feed ``ticks`` control ticks from ``t0``; the heading follows the commanded turn when ``turns``. Returns the
    commands, the final time and heading."""
    out, t = [], t0
    for _ in range(ticks):
        cmd = look(t, stopped_since, heading)
        out.append(cmd)
        if cmd is not None and turns:
            heading = math.remainder(heading + cmd, 2.0 * math.pi)
        t += DT
    return out, t, heading


def test_it_stands_for_after_s_then_turns_once_round_at_its_rate():
    cfg = LookAroundConfig(after_s=2.0, rate_rad_s=0.4)
    look = LookAround(cfg, DT, max_rate_rad_s=0.8)
    cmds, t, heading = _run(look, 20, stopped_since=0.0, t0=0.0, heading=1.0)
    assert cmds == [None] * 20 and look.looks == 0 and look.busy  # the first 2 s: standing, not yet given up
    cmds, t, heading = _run(look, 200, stopped_since=0.0, t0=t, heading=heading)
    turning = [c for c in cmds if c is not None]
    assert look.looks == 1 and not look.busy and look.finished
    assert all(c == pytest.approx(0.04) for c in turning)  # 0.4 rad/s x 0.1 s, one way
    assert sum(turning) == pytest.approx(2.0 * math.pi, abs=0.04)  # once round, not more
    assert heading == pytest.approx(1.0, abs=0.04)  # and so back where it began
    assert cmds[len(turning) :] == [None] * (200 - len(turning))  # then it stands


def test_the_rate_is_held_to_the_rovers_maneuverability():
    look = LookAround(LookAroundConfig(after_s=0.0, rate_rad_s=2.0), DT, max_rate_rad_s=0.5)
    assert look(0.0, 0.0, 0.0) == pytest.approx(0.05)


def test_resumed_mid_turn_it_turns_back_the_short_way_then_hands_back():
    cfg = LookAroundConfig(after_s=0.0, rate_rad_s=0.4, align_rad=0.05)
    look = LookAround(cfg, DT, max_rate_rad_s=0.8)
    _, t, heading = _run(look, 60, stopped_since=0.0, t0=0.0, heading=0.3)  # 2.4 rad turned, positive
    assert heading == pytest.approx(0.3 + 2.4, abs=1e-9)  # 60 ticks of 0.04 rad
    cmds, t, heading = _run(look, 100, stopped_since=None, t0=t, heading=heading)
    back = [c for c in cmds if c is not None]
    # 2.4 rad ahead of the start: the short way back is negative, within the align tolerance of 0.3 rad.
    assert back and all(c < 0 for c in back)
    assert abs(math.remainder(heading - 0.3, 2.0 * math.pi)) <= 0.05
    assert cmds[len(back) :] == [None] * (100 - len(back))
    # Handed back: the next stop looks around again, from its own heading.
    _run(look, 5, stopped_since=t, t0=t, heading=heading)
    assert look.looks == 2


def test_the_way_back_wraps_across_pi():
    look = LookAround(LookAroundConfig(after_s=0.0, rate_rad_s=0.4), DT, max_rate_rad_s=0.8)
    _run(look, 1, stopped_since=0.0, t0=0.0, heading=3.0)  # start heading 3.0 rad
    assert look(0.1, None, -3.0) == pytest.approx(-0.04)  # 3.0 is 0.28 rad below -3.0 + 2 pi: turn negative
    assert look(0.2, None, 3.04) is None  # within align_rad: handed back


def test_a_rover_that_cannot_turn_ends_its_look_around_on_the_timeout():
    cfg = LookAroundConfig(after_s=1.0, rate_rad_s=0.5, timeout_factor=2.0)
    look = LookAround(cfg, DT, max_rate_rad_s=0.8)
    cmds, _, _ = _run(look, 400, stopped_since=0.0, t0=0.0, heading=0.0, turns=False)
    n = sum(c is not None for c in cmds)
    assert look.finished and n == pytest.approx(2.0 * 2.0 * math.pi / 0.5 / DT, abs=1.5)  # 25.1 s of asking
    assert cfg.duration_s == pytest.approx(1.0 + 2.0 * 2.0 * math.pi / 0.5)


def test_disabled_it_never_commands_and_never_holds_the_give_up():
    look = LookAround(LookAroundConfig(enabled=False), DT, max_rate_rad_s=0.8)
    cmds, _, _ = _run(look, 100, stopped_since=0.0, t0=0.0, heading=0.0)
    assert cmds == [None] * 100 and not look.busy and look.looks == 0


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("after_s", -0.1, r"^LookAroundConfig.after_s must be >= 0, got -0.1$"),
        ("rate_rad_s", 0.0, r"^LookAroundConfig.rate_rad_s must be > 0, got 0.0$"),
        ("align_rad", -1.0, r"^LookAroundConfig.align_rad must be > 0, got -1.0$"),
        ("timeout_factor", 0.5, r"^LookAroundConfig.timeout_factor must be >= 1, got 0.5$"),
        ("after_s", math.nan, r"^LookAroundConfig.after_s must be >= 0, got nan$"),
    ],
)
def test_bad_settings_are_named(field, value, message):
    with pytest.raises(ValueError, match=message):
        LookAroundConfig(**{field: value})


def test_bounds_are_accepted():
    cfg = LookAroundConfig(after_s=0.0, timeout_factor=1.0)
    assert (cfg.after_s, cfg.timeout_factor) == (0.0, 1.0)
    with pytest.raises(ValueError, match="dt > 0"):
        LookAround(cfg, 0.0, 1.0)
    with pytest.raises(ValueError, match="max_rate_rad_s > 0"):
        LookAround(cfg, DT, 0.0)


def test_a_fix_accepted_mid_turn_ends_the_turn_back_at_the_stop_heading():
    # Found what it looked for: back to where the path goes, the short way, and stand there; the fail-safe decides.
    look = LookAround(LookAroundConfig(after_s=0.0, rate_rad_s=0.4, align_rad=0.05), DT, max_rate_rad_s=0.8)
    _, t, heading = _run(look, 30, stopped_since=0.0, t0=0.0, heading=-0.5)  # 1.2 rad round
    assert look(t, 0.0, heading, accepted=True) == pytest.approx(-0.04)  # at once: turning back
    cmds, t, heading = _run(look, 60, stopped_since=0.0, t0=t + DT, heading=heading - 0.04)
    back = [c for c in cmds if c is not None]
    assert back and all(c < 0 for c in back) and abs(heading + 0.5) <= 0.05
    assert look.finished and not look.busy and look.looks == 1  # this stop's look-around is over: it may give up
    assert cmds[len(back) :] == [None] * (60 - len(back))
    # Resumed, the next stop looks around again.
    assert look(t, None, heading) is None and not look.finished
    _run(look, 3, stopped_since=t + DT, t0=t + DT, heading=heading)
    assert look.looks == 2


def test_an_accepted_fix_before_the_turn_changes_nothing():
    # Standing, not yet turning: an accepted fix is the fail-safe's business (it resumes when the bound recovers).
    look = LookAround(LookAroundConfig(after_s=1.0), DT, max_rate_rad_s=0.8)
    assert look(0.5, 0.0, 0.2, accepted=True) is None
    assert look(1.0, 0.0, 0.2) == pytest.approx(0.04) and look.looks == 1


def test_the_timeout_counts_turning_time_only():
    cfg = LookAroundConfig(after_s=0.0, rate_rad_s=0.5, timeout_factor=1.0)  # 12.6 s of turning
    look = LookAround(cfg, DT, max_rate_rad_s=0.8)
    cmds, _, _ = _run(look, 100, stopped_since=0.0, t0=50.0, heading=0.0, turns=False)  # a late start
    assert all(c is not None for c in cmds) and not look.finished  # 10 s of asking, 100 s after the stop
    cmds, _, _ = _run(look, 40, stopped_since=0.0, t0=60.0, heading=0.0, turns=False)
    assert sum(c is not None for c in cmds) == pytest.approx(2.0 * math.pi / 0.5 / DT - 100, abs=1.5)
    assert look.finished


def test_where_fixes_were_accepted_while_it_stood_an_accepted_fix_mid_turn_does_not_end_the_turn():
    # A stop on the protection level alone: the standing view's fixes pass the gate. The turn goes on round (the
    # nearer landmarks it may find are what brings the bound down); the fail-safe resuming still ends it.
    cfg = LookAroundConfig(after_s=1.0, rate_rad_s=0.4, align_rad=0.05)
    look = LookAround(cfg, DT, max_rate_rad_s=0.8)
    assert look(0.5, 0.0, 0.2, accepted=True) is None  # standing: an accepted fix
    t, heading, cmds = 1.0, 0.2, []
    for _ in range(300):
        cmd = look(t, 0.0, heading, accepted=True)  # and every tick of the turn
        cmds.append(cmd)
        heading = math.remainder(heading + (cmd or 0.0), 2.0 * math.pi)
        t += DT
    turning = [c for c in cmds if c is not None]
    assert all(c > 0 for c in turning) and sum(turning) == pytest.approx(2.0 * math.pi, abs=0.04)
    assert look.finished and look.looks == 1
    # The next stop, whose standing view is refused, is a stop of the first kind again: found mid-turn, back.
    assert look(t, None, heading) is None and not look.finished
    _, t, heading = _run(look, 20, stopped_since=t + DT, t0=t + DT, heading=heading)  # 1 s standing, 1 s turning
    assert look.looks == 2 and look(t, t - 2.0 + DT, heading, accepted=True) < 0  # turning back


def test_where_fixes_were_accepted_while_it_stood_the_fail_safe_resuming_still_turns_it_back():
    look = LookAround(LookAroundConfig(after_s=0.5, rate_rad_s=0.4), DT, max_rate_rad_s=0.8)
    look(0.0, 0.0, 1.0, accepted=True)
    _, t, heading = _run(look, 30, stopped_since=0.0, t0=0.5, heading=1.0)
    assert heading > 1.5
    cmds, _, heading = _run(look, 60, stopped_since=None, t0=t, heading=heading)
    assert [c for c in cmds if c is not None] and abs(heading - 1.0) <= 0.05


def test_a_stop_that_resumed_before_its_turn_leaves_nothing_to_the_next_one():
    look = LookAround(LookAroundConfig(after_s=1.0, rate_rad_s=0.4), DT, max_rate_rad_s=0.8)
    assert look(0.2, 0.0, 0.0, accepted=True) is None  # stood, accepted, then resumed before turning
    assert look(0.5, None, 0.0) is None
    _, t, heading = _run(look, 15, stopped_since=1.0, t0=1.0, heading=0.0)  # the next stop: refused while standing
    assert look.looks == 1 and heading > 0.1
    assert look(t, 1.0, heading, accepted=True) < 0  # found mid-turn: back


def test_the_way_back_ends_within_align_rad_inclusive():
    look = LookAround(LookAroundConfig(after_s=0.0, rate_rad_s=0.4, align_rad=0.05), DT, max_rate_rad_s=0.8)
    look(0.0, 0.0, 0.0)  # the turn starts at heading 0
    assert look(0.1, None, 0.05) is None  # exactly align_rad off: handed back
    look2 = LookAround(LookAroundConfig(after_s=0.0, rate_rad_s=0.4, align_rad=0.05), DT, max_rate_rad_s=0.8)
    look2(0.0, 0.0, 0.0)
    assert look2(0.1, None, 0.0501) == pytest.approx(-0.04)


def test_the_wait_counts_from_the_stop_not_from_time_zero():
    look = LookAround(LookAroundConfig(after_s=1.0, rate_rad_s=0.4), DT, max_rate_rad_s=0.8)
    cmds, _, heading = _run(look, 15, stopped_since=5.0, t0=5.0, heading=0.0)
    assert cmds[:10] == [None] * 10 and 0.15 < heading < 0.21  # 4 or 5 ticks of turning (t sums 0.1 s steps)


def test_once_round_is_exactly_two_pi():
    # Headings fed by hand: half a turn, then the other half, sum to 2 pi exactly (float doubling is exact).
    look = LookAround(LookAroundConfig(after_s=0.0, rate_rad_s=0.4), DT, max_rate_rad_s=0.8)
    assert look(0.0, 0.0, 0.0) is not None
    assert look(0.1, 0.0, math.pi) is not None
    assert look(0.2, 0.0, 0.0) is None and look.finished


def test_the_timeout_ends_the_turn_on_the_tick_it_is_reached():
    # rate pi/2 and dt 0.5: 2 pi / rate = 4 s of turning, 8 ticks, all exact in binary.
    look = LookAround(LookAroundConfig(after_s=0.0, rate_rad_s=math.pi / 2, timeout_factor=1.0), 0.5, 2.0)
    cmds = [look(0.5 * k, 0.0, 0.0) for k in range(12)]  # a rover that cannot turn
    assert sum(c is not None for c in cmds) == 8 and look.finished
