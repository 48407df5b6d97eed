"""Guidance and wheel control: the controller alone must never take the rover out of the corridor."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
import shapely
import shapely.ops

from secnav.description.scenario import SafePath, load_scenario
from secnav.estimation import motion
from secnav.estimation.motion import MotionLimits
from secnav.guidance.controller import Guidance, GuidanceConfig, WheelController
from secnav.guidance.safe_path import build_safe_path

SCENARIO = load_scenario("sim/scenes/battlefield.yaml")
LIMITS = MotionLimits.from_limits(SCENARIO.rover.limits)
DT = SCENARIO.timing.control_dt


def drive(path_id: str, start_offset=(0.0, 0.0, 0.0), max_steps: int = 6000):
    """Close the loop on the motion model itself with a perfect state: the controller's own tracking."""
    path = SCENARIO.path(path_id)
    geo = build_safe_path(path)
    guidance = Guidance(geo, LIMITS, DT)
    x0, y0, th0 = path.start_pose
    state = np.array([x0 + start_offset[0], y0 + start_offset[1], th0 + start_offset[2], 0.0])
    traj, modes = [state[:2].copy()], []
    for _ in range(max_steps):
        cmd = guidance(state)
        modes.append(cmd.mode)
        if cmd.done:
            break
        state = motion.step(state, (cmd.v_desired, cmd.dtheta), LIMITS, DT)
        traj.append(state[:2].copy())
    return geo, np.array(traj), modes, cmd


@pytest.mark.parametrize("path_id", [p.id for p in SCENARIO.safe_paths])
def test_controller_alone_stays_inside_and_stops_at_the_goal(path_id):
    geo, traj, _, last = drive(path_id)
    assert last.done, f"did not finish: {last}"
    margins = geo.signed_distance(traj)
    # Independent check with shapely of the same corridor.
    inside = shapely.contains_xy(geo.corridor.buffer(1e-9), traj[:, 0], traj[:, 1])
    assert inside.all()
    assert margins.min() > 0.5 * geo.margin_m, f"came within {margins.min():.2f} m of the edge"
    end_err = float(np.linalg.norm(traj[-1] - geo.reference[-1]))
    assert end_err < 0.3, f"stopped {end_err:.2f} m from the goal"
    # Pure pursuit cuts corners a little; on these paths it stays well within a metre of the reference.
    assert np.abs(margins - geo.margin_m).max() < 1.0


def test_offset_start_is_pulled_back_by_the_safety_check():
    # 3.8 m left of the reference on a 4 m margin, heading outwards at full speed: the predicted position
    # leaves the hulls, so the paper's ComputeNewControlInput must steer back (mode "correct") and stay inside.
    path = SCENARIO.path("pc1-p1")
    geo = build_safe_path(path)
    x0, y0, th0 = path.start_pose
    normal = np.array([-math.sin(th0), math.cos(th0)])
    p = np.array([x0, y0]) + 3.8 * normal + 5.0 * np.array([math.cos(th0), math.sin(th0)])
    state = np.array([p[0], p[1], th0 + 0.8, 1.5])
    guidance = Guidance(geo, LIMITS, DT)
    cmd = guidance(state)
    assert cmd.mode == "correct" and not cmd.safe
    # Steering towards the next hull's centroid: a right turn (negative dtheta) here.
    assert cmd.dtheta < 0
    traj = [state[:2].copy()]
    for _ in range(300):
        cmd = guidance(state)
        state = motion.step(state, (cmd.v_desired, cmd.dtheta), LIMITS, DT)
        traj.append(state[:2].copy())
    margins = geo.signed_distance(np.array(traj))
    # 0.2 m from the edge at 1.07 m/s outwards, the limits (d = 1 m/s^2, m = 0.8 rad/s) cannot keep it in:
    # the correction must bound the excursion and bring it back for good.
    assert margins.min() > -1.0
    assert (margins[30:] > 0).all()
    assert abs(margins[-1] - geo.margin_m) < 0.5


def test_wheel_controller_inverts_the_drive_kinematics():
    rv = SCENARIO.rover
    wc = WheelController(rv.wheel_radius_m, rv.track_m, LIMITS, DT)
    for v, dth in [(1.0, 0.02), (0.5, -0.05), (1.5, 0.0), (0.2, 0.08)]:
        wl, wr = wc(v, dth)
        v_back = rv.wheel_radius_m * (wl + wr) / 2
        w_back = rv.wheel_radius_m * (wr - wl) / rv.track_m
        assert v_back == pytest.approx(min(v, LIMITS.v_max))
        assert w_back == pytest.approx(max(-LIMITS.m, min(LIMITS.m, dth / DT)))
    wl, wr = wc(5.0, 1.0)  # beyond the limits: clipped
    assert rv.wheel_radius_m * (wl + wr) / 2 == pytest.approx(LIMITS.v_max)
    assert rv.wheel_radius_m * (wr - wl) / rv.track_m == pytest.approx(LIMITS.m)


def test_guidance_config_rejects_bad_values():
    with pytest.raises(ValueError, match="lookahead_m"):
        GuidanceConfig(lookahead_m=0)
    with pytest.raises(ValueError, match="cruise_fraction"):
        GuidanceConfig(cruise_fraction=1.5)


# --------------------------------------------------------------------------------------------- mutation-found gaps
# (docs/mutation.md) One tick's command against the module docstring's definitions, computed by hand on a straight
# 30 m path (4 m margins, 10 m segments) with limits v_max 1.5, a 0.5, d 1, m 0.8 at dt 0.1.

LIM = MotionLimits(v_max=1.5, a=0.5, d=1.0, m=0.8)
STRAIGHT = build_safe_path(
    SafePath(id="s", path_class=1, points=((0.0, 0.0), (30.0, 0.0)), margin_m=4.0, segment_length_m=10.0)
)


def _expected_steer(xy, theta, target, remaining):
    cfg = GuidanceConfig()
    err = motion.wrap_angle(math.atan2(target[1] - xy[1], target[0] - xy[0]) - theta)
    dtheta = max(-LIM.m * 0.1, min(LIM.m * 0.1, cfg.heading_gain * err * 0.1))
    v = cfg.cruise_fraction * LIM.v_max * max(cfg.min_speed_fraction, math.cos(err))
    return min(v, math.sqrt(2 * cfg.stop_decel_fraction * LIM.d * remaining)), dtheta


def test_follow_command_is_pure_pursuit_at_cruise_speed():
    g = Guidance(STRAIGHT, LIM, 0.1)
    cmd = g(np.array([5.0, 0.5, 0.1, 1.0]))
    v, dtheta = _expected_steer((5.0, 0.5), 0.1, (8.0, 0.0), 25.0)  # target 3 m ahead of the projection s = 5
    assert (cmd.v_desired, cmd.dtheta) == pytest.approx((v, dtheta), rel=1e-12)
    assert cmd.mode == "follow" and cmd.safe and not cmd.done
    assert cmd.s == pytest.approx(5.0) and cmd.segment == 0


def test_the_safety_check_rolls_the_model_horizon_s_ahead():
    # On the reference, heading along it: no turn, so the prediction is ten plain motion-model steps.
    for horizon in (1.0, 0.5):
        g = Guidance(STRAIGHT, LIM, 0.1, GuidanceConfig(horizon_s=horizon))
        state = np.array([5.0, 0.0, 0.0, 1.0])
        cmd = g(state)
        s = state
        for _ in range(round(horizon / 0.1)):
            s = motion.step(s, (cmd.v_desired, 0.0), LIM, 0.1)
        assert cmd.dtheta == 0.0
        assert cmd.predicted == pytest.approx((s[0], s[1]), abs=1e-12)


def test_a_sharp_turn_slows_to_the_floor_and_saturates_the_turn():
    g = Guidance(STRAIGHT, LIM, 0.1)
    cmd = g(np.array([5.0, 0.0, 2.5, 0.2]))  # facing back: cos(err) < 0
    assert cmd.v_desired == pytest.approx(0.8 * 1.5 * 0.25)
    assert cmd.dtheta == pytest.approx(-0.08)  # m * dt, turning right towards +x
    assert cmd.mode == "follow"


def test_speed_falls_to_stop_at_the_goal():
    g = Guidance(STRAIGHT, LIM, 0.1)
    near = g(np.array([29.0, 0.0, 0.0, 1.0]))  # 1 m left: sqrt(2 * 0.5 * 1 * 1) = 1 m/s
    assert near.v_desired == pytest.approx(1.0) and near.mode == "follow"
    # The look-ahead target is clamped to the end: heading straight at (30, 0).
    side = Guidance(STRAIGHT, LIM, 0.1)(np.array([28.5, 0.3, 0.0, 1.0]))
    assert side.dtheta == pytest.approx(_expected_steer((28.5, 0.3), 0.0, (30.0, 0.0), 1.5)[1], rel=1e-12)
    for v, done in ((0.5, False), (0.01, True), (-0.01, True)):
        stop = Guidance(STRAIGHT, LIM, 0.1)(np.array([29.9, 0.1, 0.0, v]))
        assert (stop.v_desired, stop.dtheta, stop.mode, stop.safe, stop.done) == (0.0, 0.0, "stop", True, done)
        assert stop.predicted == (29.9, 0.1) and stop.s == pytest.approx(29.9)
    # goal_tolerance_m is the boundary: 0.15 m before the end is still "stop", 0.2 m is not.
    assert Guidance(STRAIGHT, LIM, 0.1)(np.array([29.85, 0.0, 0.0, 0.0])).mode == "stop"
    assert Guidance(STRAIGHT, LIM, 0.1)(np.array([29.8, 0.0, 0.0, 0.0])).mode == "follow"


def test_compute_new_control_input_heads_for_the_next_centroid_slower():
    g = Guidance(STRAIGHT, LIM, 0.1)
    state = np.array([5.0, 3.5, 1.2, 1.5])  # 0.5 m from the left edge, heading out fast
    cmd = g(state)
    assert cmd.mode == "correct" and not cmd.safe
    centroid = STRAIGHT.segments[1].centroid
    v, dtheta = _expected_steer((5.0, 3.5), 1.2, centroid, 25.0)
    assert (cmd.v_desired, cmd.dtheta) == pytest.approx((0.5 * v, dtheta), rel=1e-12)
    # On the last segment there is no next one: its own centroid.
    last = Guidance(STRAIGHT, LIM, 0.1)(np.array([25.0, 3.5, 1.2, 1.5]))
    assert last.mode == "correct" and last.segment == 2
    v, dtheta = _expected_steer((25.0, 3.5), 1.2, STRAIGHT.segments[2].centroid, 5.0)
    assert (last.v_desired, last.dtheta) == pytest.approx((0.5 * v, dtheta), rel=1e-12)


def test_a_prediction_in_the_next_hull_is_safe():
    # Just before the segment boundary at 10 m, driving along: the prediction lands in segment 1's hull.
    cmd = Guidance(STRAIGHT, LIM, 0.1)(np.array([9.5, 0.0, 0.0, 1.5]))
    assert cmd.segment == 0 and cmd.predicted[0] > 10.0 and cmd.safe and cmd.mode == "follow"


def test_progress_never_runs_back_beyond_the_backtrack_limit():
    # A hairpin: out along y = 0, back along y = 6. Near (5, 2) the lower leg is nearer, but once the rover is on
    # the upper leg (s = 41) the projection may look back only max_backtrack_m.
    hairpin = build_safe_path(
        SafePath(
            id="h",
            path_class=1,
            points=((0.0, 0.0), (20.0, 0.0), (20.0, 6.0), (0.0, 6.0)),
            margin_m=2.0,
            segment_length_m=10.0,
        )
    )
    g = Guidance(hairpin, LIM, 0.1)
    assert g(np.array([5.0, 6.0, math.pi, 1.0])).s == pytest.approx(41.0)
    cmd = g(np.array([5.0, 2.0, math.pi, 1.0]))
    assert cmd.s == pytest.approx(41.0)
    assert g.progress == pytest.approx(41.0) and cmd.segment == 4
    # 1 m back is within the limit: that projection stands, but progress and segment keep their maximum.
    assert g(np.array([6.0, 6.0, math.pi, 1.0])).s == pytest.approx(40.0)
    assert g.progress == pytest.approx(41.0) and g.segment == 4
    g.reset()
    assert (g.segment, g.progress) == (0, 0.0)
    assert g(np.array([5.0, 2.0, math.pi, 1.0])).s == pytest.approx(5.0)


ELL = build_safe_path(
    SafePath(id="l", path_class=1, points=((0.0, 0.0), (10.0, 0.0), (10.0, 30.0)), margin_m=4.0, segment_length_m=10.0)
)


def _windowed_nearest(line: shapely.LineString, start: float, xy: tuple[float, float]) -> float:
    """Arc length on ``line`` of the point nearest ``xy`` among those at arc length ``start`` or more (shapely)."""
    part = shapely.ops.substring(line, start, line.length)
    return start + part.project(shapely.Point(xy))


@pytest.mark.parametrize("y", [0.0, 5.0, 10.0, 12.9])
def test_a_point_behind_the_search_start_on_the_last_edge_projects_onto_the_start(y):
    # An L whose last edge is 30 m long. At (10, 15) the rover is at s = 25, so the search starts at 23, on the
    # last edge; a point level with s = 10 + y < 23 lies behind the start on both edges. The nearest point from
    # 23 on is 23 itself, not the path's beginning (which an argmin over all-excluded edges would give).
    g = Guidance(ELL, LIM, 0.1)
    assert g(np.array([10.0, 15.0, math.pi / 2, 1.0])).s == pytest.approx(25.0)
    cmd = g(np.array([10.5, y, math.pi / 2, 1.0]))
    want = _windowed_nearest(shapely.LineString(ELL.reference), 25.0 - g.config.max_backtrack_m, (10.5, y))
    assert cmd.s == pytest.approx(want, abs=1e-9) and want == pytest.approx(23.0)
    assert g.progress == pytest.approx(25.0) and not cmd.done


def test_wheel_controller_clips_reverse_and_turn_rate_and_names_bad_values():
    rv = SCENARIO.rover
    wc = WheelController(rv.wheel_radius_m, rv.track_m, LIMITS, DT)
    np.testing.assert_array_equal(wc(-1.0, 0.0), [0.0, 0.0])  # no reversing
    wl, wr = wc(1.0, -1.0)
    assert rv.wheel_radius_m * (wr - wl) / rv.track_m == pytest.approx(-LIMITS.m)
    for args in ((0.0, 1.0, LIMITS, 0.1), (0.3, 0.0, LIMITS, 0.1), (0.3, 1.0, LIMITS, 0.0)):
        with pytest.raises(ValueError, match=r"^wheel_radius_m, track_m and dt must be > 0$"):
            WheelController(*args)


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("lookahead_m", 0.0, "must be > 0, got 0.0"),
        ("heading_gain", -1.0, "must be > 0, got -1.0"),
        ("horizon_s", 0.0, "must be > 0, got 0.0"),
        ("goal_tolerance_m", 0.0, "must be > 0, got 0.0"),
        ("cruise_fraction", 0.0, "must be > 0, got 0.0"),
        ("correction_speed_fraction", 1.01, "must be in (0, 1], got 1.01"),
        ("min_speed_fraction", 0.0, "must be in (0, 1], got 0.0"),
        ("stop_decel_fraction", 2.0, "must be in (0, 1], got 2.0"),
    ],
)
def test_guidance_config_names_the_field_and_its_range(field, value, message):
    with pytest.raises(ValueError, match=rf"^GuidanceConfig\.{field} {re.escape(message)}$"):
        GuidanceConfig(**{field: value})
    GuidanceConfig(**{field: 1.0})  # the upper end of (0, 1] and any positive value are fine
