"""Guidance and wheel control: the controller alone must never take the rover out of the corridor."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely

from secnav.description.scenario import load_scenario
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
