"""The differential-drive rover: chassis, two driven wheels, casters, encoders and the stereo mast.

The body origin is the midpoint of the wheel axle, so the rover turns about it and its planar pose
(x, y, heading) is the paper's state. The scenario's motion-model limits become physical limits:
``v_max`` bounds the wheel-velocity actuators, and the accelerations bound the wheel torques.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from secnav.description.rover_geometry import CAMERA_X, CHASSIS_HALF, CHASSIS_OFFSET, LEFT_CAMERA_Y, right_camera_y
from secnav.description.scenario import Camera, Rover
from secnav.world import geom_groups

ROVER = "rover"
ROOT_JOINT = "rover/root"  # the free joint: qpos holds position (3) then orientation quaternion (4)
LEFT_WHEEL = "rover/left_wheel"
RIGHT_WHEEL = "rover/right_wheel"
LEFT_MOTOR = "rover/left_motor"
RIGHT_MOTOR = "rover/right_motor"
LEFT_CAMERA = "rig/left"
RIGHT_CAMERA = "rig/right"
IMU_SITE = "rover/imu"
GYRO = "rover/gyro"
LEFT_ENCODER = "rover/left_encoder"
RIGHT_ENCODER = "rover/right_encoder"

WHEEL_HALF_WIDTH = 0.04
CASTER_X = 0.36  # casters fore and aft of the axle
CASTER_GAP = 0.004  # the front caster floats this far above flat ground: weight stays on the wheels
WHEEL_FRICTION = (1.2, 0.02, 0.002)
# Torque headroom over m * max(a, d): enough to climb gentle slopes and overcome rolling loss.
TORQUE_HEADROOM = 3.0
VELOCITY_GAIN = 25.0  # N m per rad/s of wheel-speed error: tracks within 0.2 %, stable at 2 ms

# MuJoCo cameras look along their -z with +y up; ours look along the body's +x with +z up.
_CAM_XYAXES = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, 1.0]])


def camera_quat() -> np.ndarray:
    """Quaternion (wxyz) of a forward-looking camera in the rover body frame."""
    x, y = _CAM_XYAXES
    mat = np.stack([x, y, np.cross(x, y)], axis=1)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, mat.flatten())
    return quat


@dataclass(frozen=True)
class RoverGeometry:
    wheel_radius_m: float
    track_m: float
    max_wheel_speed: float  # rad/s
    max_wheel_torque: float  # N m


def geometry(rover: Rover) -> RoverGeometry:
    lim = rover.limits
    return RoverGeometry(
        wheel_radius_m=rover.wheel_radius_m,
        track_m=rover.track_m,
        max_wheel_speed=lim.v_max / rover.wheel_radius_m,
        max_wheel_torque=TORQUE_HEADROOM * rover.mass_kg * max(lim.a, lim.d) * rover.wheel_radius_m / 2,
    )


def add_rover(spec: mujoco.MjSpec, rover: Rover, camera: Camera) -> RoverGeometry:
    """Add the rover (free body at the origin) with its actuators, sensors and stereo rig."""
    geo = geometry(rover)
    wheel_mass = 0.08 * rover.mass_kg
    mast_mass = 0.03 * rover.mass_kg
    chassis_mass = rover.mass_kg - 2 * wheel_mass - mast_mass

    spec.add_material(name="rover/paint", rgba=[0.25, 0.3, 0.2, 1.0], specular=0.3)
    spec.add_material(name="rover/rubber", rgba=[0.08, 0.08, 0.08, 1.0], specular=0.1)
    spec.add_material(name="rover/metal", rgba=[0.6, 0.6, 0.62, 1.0], specular=0.6)

    body = spec.worldbody.add_body(name=ROVER, pos=[0.0, 0.0, rover.wheel_radius_m])
    body.add_freejoint(name=ROOT_JOINT)
    _chassis(body, rover.wheel_radius_m, chassis_mass)
    _mast_and_rig(body, rover.wheel_radius_m, mast_mass, camera)
    for side, sign in (("left", 1.0), ("right", -1.0)):
        _wheel(spec, body, side, sign, rover, wheel_mass, geo)
    spec.add_sensor(name=GYRO, type=mujoco.mjtSensor.mjSENS_GYRO, objtype=mujoco.mjtObj.mjOBJ_SITE, objname=IMU_SITE)
    return geo


def _chassis(body: mujoco.MjsBody, r: float, chassis_mass: float) -> None:
    # Chassis centre of mass a little behind the axle, so the rover rests on the rear caster.
    body.add_geom(
        name="rover/chassis",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=list(CHASSIS_HALF),
        pos=list(CHASSIS_OFFSET),
        mass=chassis_mass,
        material="rover/paint",
    )
    caster_r = 0.05
    for name, x, gap in (("rear", -CASTER_X, 0.0), ("front", CASTER_X, CASTER_GAP)):
        # Frictionless ball casters: they carry load but never steer or brake the rover. MuJoCo takes
        # the larger condim of a pair unless one geom has priority, so the casters need priority 1.
        body.add_geom(
            name=f"rover/{name}_caster",
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            size=[caster_r, 0, 0],
            pos=[x, 0.0, -r + caster_r + gap],
            condim=1,
            priority=1,
            mass=0.2,
            material="rover/metal",
        )


def _mast_and_rig(body: mujoco.MjsBody, r: float, mast_mass: float, camera: Camera) -> None:
    mast_h = camera.mast_height_m - r  # the mast top is at mast_height above flat ground
    body.add_geom(
        name="rover/mast",
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[0.025, mast_h / 2, 0],
        pos=[0.0, 0.0, mast_h / 2],
        mass=mast_mass,
        material="rover/metal",
        contype=0,
        conaffinity=0,
    )
    bar_half = max(LEFT_CAMERA_Y, -right_camera_y(camera.baseline_m)) + 0.04
    body.add_geom(
        name="rover/rig_bar",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[0.02, bar_half, 0.015],
        pos=[CAMERA_X - 0.03, 0.0, mast_h],
        mass=0.1,
        material="rover/metal",
        contype=0,
        conaffinity=0,
    )
    body.add_site(name=IMU_SITE, pos=[0.0, 0.0, 0.0])
    quat = camera_quat()
    fovy = camera.fovy_deg
    for name, y in ((LEFT_CAMERA, LEFT_CAMERA_Y), (RIGHT_CAMERA, right_camera_y(camera.baseline_m))):
        cam = body.add_camera(name=name, pos=[CAMERA_X, y, mast_h], quat=quat.tolist(), fovy=fovy)
        cam.resolution = list(camera.resolution)


def _wheel(
    spec: mujoco.MjSpec,
    body: mujoco.MjsBody,
    side: str,
    sign: float,
    rover: Rover,
    wheel_mass: float,
    geo: RoverGeometry,
) -> None:
    """One driven wheel: its body and hinge, tyre, contact sphere, velocity servo, encoder and rate sensor."""
    r = rover.wheel_radius_m
    wheel_quat = [math.cos(math.pi / 4), math.sin(math.pi / 4), 0.0, 0.0]  # cylinder axis along body y
    wheel = body.add_body(name=f"rover/{side}_wheel_body", pos=[0.0, sign * rover.track_m / 2, 0.0])
    wheel.add_joint(
        name=f"rover/{side}_wheel",
        type=mujoco.mjtJoint.mjJNT_HINGE,
        axis=[0.0, 1.0, 0.0],
        damping=0.05,
        armature=0.01,
    )
    wheel.add_geom(
        name=f"rover/{side}_tyre",
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[r, WHEEL_HALF_WIDTH, 0],
        quat=wheel_quat,
        mass=wheel_mass,
        material="rover/rubber",
        contype=0,
        conaffinity=0,
    )
    # Contact through a sphere of the tyre's radius: on the ground it touches at the same point as
    # the cylinder, and sphere-plane/sphere-heightfield contacts are several times cheaper than
    # the general convex collider a cylinder needs on a heightfield.
    wheel.add_geom(
        name=f"rover/{side}_contact",
        type=mujoco.mjtGeom.mjGEOM_SPHERE,
        size=[r, 0, 0],
        mass=0.0,
        friction=list(WHEEL_FRICTION),
        condim=3,
        group=geom_groups.COLLISION_ONLY,
        rgba=[0, 0, 0, 0],
    )
    act = spec.add_actuator(
        name=f"rover/{side}_motor",
        trntype=mujoco.mjtTrn.mjTRN_JOINT,
        target=f"rover/{side}_wheel",
    )
    act.set_to_velocity(kv=VELOCITY_GAIN)
    act.ctrllimited = True
    act.ctrlrange = [-geo.max_wheel_speed, geo.max_wheel_speed]
    act.forcelimited = True
    act.forcerange = [-geo.max_wheel_torque, geo.max_wheel_torque]
    spec.add_sensor(
        name=f"rover/{side}_encoder",
        type=mujoco.mjtSensor.mjSENS_JOINTPOS,
        objtype=mujoco.mjtObj.mjOBJ_JOINT,
        objname=f"rover/{side}_wheel",
    )
    spec.add_sensor(
        name=f"rover/{side}_wheel_rate",
        type=mujoco.mjtSensor.mjSENS_JOINTVEL,
        objtype=mujoco.mjtObj.mjOBJ_JOINT,
        objname=f"rover/{side}_wheel",
    )
