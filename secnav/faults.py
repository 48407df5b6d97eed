"""Fault and attack injection: the faults of docs/faults.md staged in the MuJoCo world, the images and the detector.

The episode (:mod:`secnav.episode`) turns the episode's faults (the scenario's ``faults:`` and ``--fault``) into
a :class:`FaultPlan` before it builds the world: which landmark each fault targets, where a moved landmark and a
decoy go, where the slip patch lies, the rig's true baseline. The plan adds the decoys to the MuJoCo spec
(:meth:`FaultPlan.extend_spec`, hidden below ground until their time) and gives the scenario the world is built
from (:meth:`FaultPlan.world_scenario`: the cameras at the true baseline; the rover keeps the calibrated one).

:class:`FaultInjector` then takes the rover's sensor's place in the environment and wraps it: the task calls it
on every control tick with the physics, so it first acts on the world (a landmark's geom moved, hidden or a decoy
shown; the wheels' contact friction on the slip patch; the rover's free joint displaced), then lets the wrapped
sensor observe the changed world, then acts on what the sensor returns (frames blacked out or lost). Detector
faults act through :meth:`FaultInjector.edit_detections`, which the episode puts behind YOLO (rendered
perception, :class:`~secnav.perception.detection_faults.FaultyDetector`) or into the sensor model (model
perception). In model perception the sensor model is told the world's true landmarks
(:meth:`~secnav.perception.sensor_model.SensorModel.set_truth`), so a fault means the same in both.

Randomness: each fault draws from its own child of the episode's generator (``rng.spawn``, taken after the sensor
model's), so a fault never shifts the gyro's or the sensor model's draws. Each activation and each world change
is an :class:`FaultEvent` (for the Rerun log); :meth:`FaultInjector.summary` is ``summary.json``'s ``faults``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np
from dm_control import mujoco as dm_mujoco
from dm_env import specs

from secnav.description.catalog import LANDMARK_CLASSES
from secnav.description.faults import DETECTOR_FAULTS, LANDMARK_FAULTS, FaultSpec, check_fault_set
from secnav.description.scenario import Landmark, Scenario
from secnav.env import Sensor, true_pose
from secnav.guidance.safe_path import SafePathGeometry
from secnav.perception import detection_faults
from secnav.perception.detector import Detection
from secnav.perception.results import LanBLocResult
from secnav.sensors import ModelSensor
from secnav.world import rover as rover_parts
from secnav.world import terrain
from secnav.world.build import World, root_qpos_address

HIDDEN_Z_M = -1000.0  # a hidden landmark or decoy waits this far below the ground (no camera sees it)
DEFAULT_SLIP_LENGTH_M = 10.0
SLIP_PRIORITY = 2  # above the casters' 1: the wheel's friction (MU on the patch) then sets its ground contacts


@dataclass(frozen=True)
class FaultEvent:
    """Something a fault did at a time: for the Rerun log (``point``: a place to mark on the map)."""

    t: float
    fault: int  # index in the plan
    name: str
    text: str
    point: tuple[float, float] | None = None


@dataclass(frozen=True)
class PlannedFault:
    """One fault with what the plan resolved for it: its target, its direction, its place."""

    spec: FaultSpec
    target: str | None = None  # the landmark (landmark faults)
    direction: tuple[float, float] | None = None  # unit vector (spoof, spoof_ramp, decoy; kidnap if given)
    place: tuple[float, float] | None = None  # the moved landmark's or the decoy's position
    patch: tuple[float, float, float, float, float] | None = None  # slip: centre x, y, heading, length, width
    decoy_geom: str | None = None


class FaultPlan:
    """The faults of one episode resolved against the scenario and the path (see the module docstring).

    ``cruise_mps`` turns a start time into a place along the path, for the rule that picks "the next landmark to
    be used" (docs/faults.md): among the landmarks within the camera's range and horizontal field of view from
    the reference point where the fault starts, looking along the path, the nearest; if none, the nearest one.
    """

    def __init__(
        self,
        scenario: Scenario,
        faults: Sequence[FaultSpec],
        geometry: SafePathGeometry,
        cruise_mps: float,
        hfov_rad: float,
    ) -> None:
        self.scenario = scenario
        self.geometry = geometry
        self._cruise = float(cruise_mps)
        self._hfov = float(hfov_rad)
        check_fault_set(faults)  # the scenario's and the episode's together
        ids = {lm.id for lm in scenario.landmarks}
        for f in faults:
            if f.landmark is not None and f.landmark not in ids:
                raise ValueError(f"fault {f.canonical}: no landmark with id {f.landmark!r}")
        self.faults = tuple(self._plan(i, f) for i, f in enumerate(faults))

    # -- resolution ---------------------------------------------------------------------------------------------
    def _plan(self, i: int, f: FaultSpec) -> PlannedFault:
        if f.name in LANDMARK_FAULTS:
            target = f.landmark or self.next_landmark(self.start_arc_length(f))
            lm = self.scenario.landmark(target)
            if f.name == "remove":
                return PlannedFault(f, target)
            u = _unit_from_deg(f.dir_deg) if f.dir_deg is not None else self._away_from_path(lm.position)
            place = None
            if f.name in ("spoof", "decoy"):
                place = (lm.position[0] + f.value * u[0], lm.position[1] + f.value * u[1])
            return PlannedFault(f, target, u, place, decoy_geom=f"fault/decoy{i}" if f.name == "decoy" else None)
        if f.name == "slip":
            return PlannedFault(f, patch=self._patch(f))
        if f.name == "kidnap" and f.dir_deg is not None:
            return PlannedFault(f, direction=_unit_from_deg(f.dir_deg))
        return PlannedFault(f)

    def start_arc_length(self, f: FaultSpec) -> float:
        """Where along the reference the fault starts: ``at`` in metres, or the time at cruise speed."""
        if f.at_m is not None:
            return min(f.at_m, self.geometry.length_m)
        return min((f.at_s or 0.0) * self._cruise, self.geometry.length_m)

    def next_landmark(self, s: float) -> str:
        """The landmark the rover is to use next from arc length ``s`` (the class docstring's rule)."""
        p = self.geometry.point_at(s)
        q = self.geometry.point_at(min(s + 1.0, self.geometry.length_m))
        if np.allclose(p, q):
            q = p + (p - self.geometry.point_at(max(s - 1.0, 0.0)))
        heading = math.atan2(q[1] - p[1], q[0] - p[0])
        best: tuple[float, str] | None = None
        nearest: tuple[float, str] | None = None
        for lm in self.scenario.landmarks:
            d = math.hypot(lm.position[0] - p[0], lm.position[1] - p[1])
            b = math.atan2(lm.position[1] - p[1], lm.position[0] - p[0]) - heading
            b = math.atan2(math.sin(b), math.cos(b))
            if d <= self.scenario.camera.max_range_m and abs(b) <= self._hfov / 2 and (best is None or d < best[0]):
                best = (d, lm.id)
            if nearest is None or d < nearest[0]:
                nearest = (d, lm.id)
        assert nearest is not None  # a scenario has >= 3 landmarks
        return (best or nearest)[1]

    def _away_from_path(self, xy: Sequence[float]) -> tuple[float, float]:
        """The unit vector from the reference's nearest point to ``xy``: moving along it never crosses the path."""
        s, _ = self.geometry.project(np.asarray(xy, dtype=float))
        p = self.geometry.point_at(s)
        v = np.asarray(xy, dtype=float) - p
        n = float(np.hypot(*v))
        return (float(v[0] / n), float(v[1] / n)) if n > 1e-9 else (1.0, 0.0)

    def _patch(self, f: FaultSpec) -> tuple[float, float, float, float, float]:
        length = f.len_m or DEFAULT_SLIP_LENGTH_M
        width = f.width_m or 2.0 * self.geometry.margin_m + 2.0
        start = f.at_m if f.at_m is not None else max(self.geometry.length_m / 2 - length / 2, 0.0)
        a = self.geometry.point_at(start)
        b = self.geometry.point_at(min(start + length, self.geometry.length_m))
        c = (a + b) / 2
        heading = math.atan2(b[1] - a[1], b[0] - a[0])
        return (float(c[0]), float(c[1]), heading, float(max(np.hypot(*(b - a)), 0.5)), float(width))

    # -- the world ----------------------------------------------------------------------------------------------
    @property
    def baseline_factor(self) -> float:
        for pf in self.faults:
            if pf.spec.name == "baseline_error":
                return float(pf.spec.value)
        return 1.0

    def world_scenario(self, scenario: Scenario) -> Scenario:
        """``scenario`` as the world is built: the right camera at the true baseline (``baseline_error``)."""
        if self.baseline_factor == 1.0:
            return scenario
        cam = dataclasses.replace(scenario.camera, baseline_m=scenario.camera.baseline_m * self.baseline_factor)
        return dataclasses.replace(scenario, camera=cam)

    def extend_spec(self, spec: mujoco.MjSpec) -> None:
        """Add each decoy: a copy of its landmark's geom (mesh, material, yaw), hidden below the ground."""
        for pf in self.faults:
            if pf.decoy_geom is None:
                continue
            src = spec.geom(f"landmark/{pf.target}")
            spec.worldbody.add_geom(
                name=pf.decoy_geom,
                type=mujoco.mjtGeom.mjGEOM_MESH,
                meshname=src.meshname,
                material=src.material,
                pos=[pf.place[0], pf.place[1], HIDDEN_Z_M],
                quat=list(src.quat),
                group=src.group,
            )


def _unit_from_deg(deg: float) -> tuple[float, float]:
    return (math.cos(math.radians(deg)), math.sin(math.radians(deg)))


@dataclass
class _Runtime:
    """One fault's state in an episode: when it became active, what it did."""

    planned: PlannedFault
    rng: np.random.Generator
    active_from_s: float | None = None
    counts: dict[str, Any] = field(default_factory=dict)


class FaultInjector:
    """The rover's sensor with the plan's faults injected (a :class:`secnav.env.Sensor`; module docstring).

    ``rng``: the episode's generator; each fault takes its own child from it here.
    """

    def __init__(self, plan: FaultPlan, world: World, sensor: Sensor, rng: np.random.Generator) -> None:
        self.plan = plan
        self.world = world
        self.sensor = sensor
        self.scenario = plan.scenario
        self.faults = [_Runtime(pf, child) for pf, child in zip(plan.faults, rng.spawn(len(plan.faults)), strict=True)]
        self.events: list[FaultEvent] = []
        self.now = 0.0
        self._progress = 0.0
        model = world.model
        self._geom = {lm.id: world.geom_id(f"landmark/{lm.id}") for lm in self.scenario.landmarks}
        self._geom_pos0 = model.geom_pos.copy()
        self._wheels = [
            (world.geom_id(f"rover/{side}_contact"), mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body))
            for side, body in (("left", "rover/left_wheel_body"), ("right", "rover/right_wheel_body"))
        ]
        self._friction0 = model.geom_friction.copy()
        self._priority0 = model.geom_priority.copy()
        self._classes = sorted({lm.cls for lm in self.scenario.landmarks})
        self._class_ids = [(c, LANDMARK_CLASSES.index(c)) for c in self._classes]
        self._held: tuple[np.ndarray, np.ndarray] | None = None
        if isinstance(sensor, ModelSensor):
            sensor.edit = self.edit_detections
        self._truth_dirty = False
        self._true_xy: dict[str, tuple[float, float] | None] = {
            lm.id: tuple(lm.position) for lm in self.scenario.landmarks
        }

    # -- the Sensor protocol ----------------------------------------------------------------------------------
    @property
    def timings(self) -> Mapping[str, float]:
        return self.sensor.timings

    @property
    def last_result(self) -> LanBLocResult | None:
        return self.sensor.last_result

    def observation_spec(self) -> Mapping[str, specs.Array]:
        return self.sensor.observation_spec()  # the sensors declare frame_lost; a lost frame sets it

    def reset(self, physics: dm_mujoco.Physics) -> None:
        model = physics.model.ptr
        model.geom_pos[:] = self._geom_pos0
        model.geom_friction[:] = self._friction0
        model.geom_priority[:] = self._priority0
        for rt in self.faults:
            rt.active_from_s, rt.counts = None, _initial_counts(rt.planned.spec.name)
        self.events.clear()
        self.now, self._progress, self._held = 0.0, 0.0, None
        self._true_xy = {lm.id: tuple(lm.position) for lm in self.scenario.landmarks}
        self._set_truth()
        self.sensor.reset(physics)

    def observe(self, physics: dm_mujoco.Physics, capture: bool) -> Mapping[str, np.ndarray]:
        self.now = float(physics.data.time)
        pose = true_pose(physics)
        s, _ = self.plan.geometry.project(np.array(pose[:2]))
        self._progress = max(self._progress, float(s))
        for rt in self.faults:
            self._step_world(rt, physics, pose)
        if self._truth_dirty and capture:  # the sensor model looks only on capture ticks
            self._set_truth()
        obs = dict(self.sensor.observe(physics, capture))
        return self._after_observe(obs, capture)

    def close(self) -> None:
        self.sensor.close()

    # -- activation -------------------------------------------------------------------------------------------
    def _starts(self, rt: _Runtime) -> bool:
        """Whether the fault is active now (switching it on, with an event, the first time)."""
        spec = rt.planned.spec
        if rt.active_from_s is not None:
            return True
        if spec.name == "slip" or spec.name == "baseline_error":
            return False  # active by place (slip) or from the build (baseline_error): set where they act
        due = self._progress >= spec.at_m if spec.at_m is not None else self.now >= (spec.at_s or 0.0) - 1e-9
        if due:
            self._activate(rt, f"{spec.canonical} active")
        return due

    def _activate(self, rt: _Runtime, text: str, point: tuple[float, float] | None = None) -> None:
        rt.active_from_s = self.now
        self._event(rt, text, point)

    def _event(self, rt: _Runtime, text: str, point: tuple[float, float] | None = None) -> None:
        self.events.append(FaultEvent(self.now, self.faults.index(rt), rt.planned.spec.name, text, point))

    def _window(self, rt: _Runtime, duration: float | None) -> bool:
        """Active and within ``duration`` seconds of its start (None: to the end)."""
        if not self._starts(rt):
            return False
        return duration is None or self.now < rt.active_from_s + duration - 1e-9

    # -- the world --------------------------------------------------------------------------------------------
    def _step_world(self, rt: _Runtime, physics: dm_mujoco.Physics, pose: tuple[float, float, float]) -> None:
        name = rt.planned.spec.name
        if name == "slip":
            self._slip(rt, physics)
        elif name == "baseline_error" and rt.active_from_s is None:
            f = self.plan.baseline_factor
            base = self.scenario.camera.baseline_m
            self._activate(rt, f"stereo baseline {base * f:.4f} m, calibrated {base:.4f} m (factor {f:g})")
            rt.counts.update(true_baseline_m=base * f, calibrated_baseline_m=base)
        elif name in LANDMARK_FAULTS:
            self._landmark_fault(rt, physics)
        elif name == "kidnap" and rt.counts.get("done") is False and self._starts(rt):
            self._kidnap(rt, physics, pose)

    def _landmark_fault(self, rt: _Runtime, physics: dm_mujoco.Physics) -> None:
        pf = rt.planned
        was_active = rt.active_from_s is not None
        if not self._starts(rt):
            return
        spec, lm = pf.spec, self.scenario.landmark(pf.target)
        if spec.name == "spoof_ramp":
            d = spec.value * (self.now - rt.active_from_s)
            d = min(d, spec.max_m) if spec.max_m is not None else d
            place = (lm.position[0] + d * pf.direction[0], lm.position[1] + d * pf.direction[1])
            self._move(physics, pf.target, place)
            rt.counts.update(displacement_m=d, true_position=list(place))
            if not was_active or int(d) > int(rt.counts.get("_logged_m", 0)):
                rt.counts["_logged_m"] = int(d)
                self._event(rt, f"landmark {pf.target} moved {d:.1f} m from its map position", place)
            return
        if was_active:
            return
        if spec.name == "spoof":
            self._move(physics, pf.target, pf.place)
            rt.counts.update(displacement_m=spec.value, true_position=list(pf.place))
            self._event(rt, f"landmark {pf.target} moved {spec.value:g} m to {_xy(pf.place)}", pf.place)
        elif spec.name == "remove":
            self._move(physics, pf.target, None)
            self._event(rt, f"landmark {pf.target} removed", tuple(lm.position))
        elif spec.name == "decoy":
            self._shift(physics, self.world.geom_id(pf.decoy_geom), (0.0, 0.0, self._ground(pf.place) - HIDDEN_Z_M))
            rt.counts.update(decoy_class=lm.cls, decoy_position=list(pf.place))
            self._event(rt, f"decoy of {pf.target} ({lm.cls}) placed at {_xy(pf.place)}", pf.place)
        self._truth_dirty = True

    def _move(self, physics: dm_mujoco.Physics, landmark: str, xy: Sequence[float] | None) -> None:
        """A landmark's geom to stand at ``xy`` on the ground (None: hidden below it)."""
        old = self.scenario.landmark(landmark).position
        if xy is None:
            delta = (0.0, 0.0, HIDDEN_Z_M)
        else:
            delta = (xy[0] - old[0], xy[1] - old[1], self._ground(xy) - self._ground(old))
        self._shift(physics, self._geom[landmark], delta)
        self._true_xy[landmark] = None if xy is None else (float(xy[0]), float(xy[1]))

    def _shift(self, physics: dm_mujoco.Physics, gid: int, delta: Sequence[float]) -> None:
        """A static geom displaced by ``delta`` from where it was built, in the model and in the data's current
        kinematics, so this tick's render already sees it (no mj_forward: the rover's state is not touched).
        By deltas because MuJoCo recentres a mesh geom's frame on the mesh, so geom_pos is not the landmark's foot."""
        pos = self._geom_pos0[gid] + np.asarray(delta, dtype=float)
        physics.model.ptr.geom_pos[gid] = pos
        physics.data.ptr.geom_xpos[gid] = pos
        self._truth_dirty = True

    def _ground(self, xy: Sequence[float]) -> float:
        return float(terrain.height(self.scenario, xy[0], xy[1]))

    def _kidnap(self, rt: _Runtime, physics: dm_mujoco.Physics, pose: tuple[float, float, float]) -> None:
        pf = rt.planned
        u = pf.direction or (math.cos(pose[2]), math.sin(pose[2]))  # default: straight ahead
        d = float(pf.spec.value)
        x1, y1 = pose[0] + d * u[0], pose[1] + d * u[1]
        adr = root_qpos_address(physics.model.ptr)
        qpos = physics.data.qpos
        dz = float(terrain.height(self.scenario, x1, y1) - terrain.height(self.scenario, pose[0], pose[1]))
        qpos[adr : adr + 3] += np.array([x1 - pose[0], y1 - pose[1], dz])
        physics.forward()  # the new pose's kinematics, for this tick's truth, render and sensors
        rt.counts.update(done=True, from_xy=[pose[0], pose[1]], to_xy=[x1, y1])
        self._event(rt, f"rover displaced {d:g} m from {_xy(pose[:2])} to {_xy((x1, y1))}", (x1, y1))

    def _slip(self, rt: _Runtime, physics: dm_mujoco.Physics) -> None:
        """Each wheel's ground contact takes the patch's friction while the wheel is over the patch."""
        cx, cy, heading, length, width = rt.planned.patch
        c, s = math.cos(heading), math.sin(heading)
        model, data = physics.model.ptr, physics.data.ptr
        on_any = False
        for gid, bid in self._wheels:
            dx, dy = data.xpos[bid, 0] - cx, data.xpos[bid, 1] - cy
            on = abs(c * dx + s * dy) <= length / 2 and abs(-s * dx + c * dy) <= width / 2
            on_any |= on
            model.geom_friction[gid, 0] = rt.planned.spec.value if on else self._friction0[gid, 0]
            model.geom_priority[gid] = SLIP_PRIORITY if on else self._priority0[gid]
        self._slip_odometry(rt, physics, on_any)

    def _slip_odometry(self, rt: _Runtime, physics: dm_mujoco.Physics, on: bool) -> None:
        """Wheel-odometry distance against the true distance driven while on the patch (what the fault does)."""
        data = physics.data.ptr
        xy = data.xpos[self._wheels[0][1]][:2] + data.xpos[self._wheels[1][1]][:2]
        angles = np.array(
            [
                physics.named.data.sensordata[rover_parts.LEFT_ENCODER][0],
                physics.named.data.sensordata[rover_parts.RIGHT_ENCODER][0],
            ]
        )
        prev = rt.counts.pop("_prev", None)
        if on:
            if rt.active_from_s is None:
                self._activate(rt, f"wheels on the slip patch (friction {rt.planned.spec.value:g})", _patch_xy(rt))
            if prev is not None:
                r = self.scenario.rover.wheel_radius_m
                rt.counts["odometry_m"] += r * float(np.mean(angles - prev[1]))
                rt.counts["true_m"] += float(np.hypot(*((xy - prev[0]) / 2)))
            rt.counts["ticks_on_patch"] += 1
            rt.counts["_prev"] = (xy.copy(), angles)

    def _set_truth(self) -> None:
        """Tell the sensor model which landmarks really stand where (model perception; rendering sees the geoms)."""
        self._truth_dirty = False
        if not isinstance(self.sensor, ModelSensor):
            return
        self.sensor.sensor_model.set_truth(self.true_landmarks(), 1.0 / self.plan.baseline_factor)

    def true_landmarks(self) -> list[Landmark]:
        """The landmarks as they stand now: the decoys placed so far, then the map's, moved or removed.

        Decoys first: in the sensor model's one-detection-per-class step (all scores 1, the first wins) a decoy in
        view beats the real landmark of its class, the worst case of YOLO scoring the two alike."""
        out = []
        for i, rt in enumerate(self.faults):
            pf = rt.planned
            if pf.decoy_geom is not None and rt.active_from_s is not None:
                lm = self.scenario.landmark(pf.target)
                out.append(dataclasses.replace(lm, id=f"decoy{i}", position=pf.place))
        for lm in self.scenario.landmarks:
            xy = self._true_xy[lm.id]
            if xy is not None:
                out.append(lm if xy == tuple(lm.position) else dataclasses.replace(lm, position=xy))
        return out

    # -- the images and the detector --------------------------------------------------------------------------
    def _after_observe(self, obs: dict[str, np.ndarray], capture: bool) -> dict[str, np.ndarray]:
        lost = False
        if capture:
            for rt in self.faults:
                spec = rt.planned.spec
                if spec.name == "drop" and self._window(rt, spec.for_s):
                    u = rt.rng.random()
                    rt.counts["frames"] += 1
                    if u < spec.value:
                        rt.counts["frames_dropped"] += 1
                        lost = True
                elif spec.name == "blind" and self._window(rt, spec.value):
                    rt.counts["frames_blinded"] += 1
                    obs = self._blind(obs, spec.mode or "black")
            if lost:
                obs = self._lost(obs)
        if "left" in obs and not lost:
            self._held = (obs["left"], obs["right"])
        obs["frame_lost"] = np.bool_(lost)
        return obs

    def _blind(self, obs: dict[str, np.ndarray], mode: str) -> dict[str, np.ndarray]:
        if "left" in obs:
            fill = 0 if mode == "black" else 255
            obs["left"] = np.full_like(obs["left"], fill)
            obs["right"] = np.full_like(obs["right"], fill)
        return obs

    def _lost(self, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """A lost frame: no new pair (the last one is held) and no fix."""
        if "left" in obs and self._held is not None:
            obs["left"], obs["right"] = self._held
        if isinstance(self.sensor, ModelSensor):
            obs.update(self.sensor.empty_entries())
        return obs

    def blinded(self) -> bool:
        """Whether a ``blind`` fault blacks out the current frame (model perception: nothing is detected)."""
        return any(rt.planned.spec.name == "blind" and self._window(rt, rt.planned.spec.value) for rt in self.faults)

    def edit_detections(self, detections: list[Detection], image_size: tuple[int, int]) -> list[Detection]:
        """The frame's detections through the active detector faults, in the plan's order (counted)."""
        if isinstance(self.sensor, ModelSensor) and self.blinded():
            return []  # a black frame shows no landmark; rendered perception gets the black images themselves
        for rt in self.faults:
            spec = rt.planned.spec
            if spec.name not in DETECTOR_FAULTS or not self._window(rt, spec.for_s):
                continue
            rt.counts["frames"] += 1
            if spec.name == "miss":
                kept = detection_faults.miss(detections, spec.value, rt.rng)
                rt.counts["detections_removed"] += len(detections) - len(kept)
                detections = kept
            elif spec.name == "confuse":
                detections, swapped = detection_faults.confuse(detections, spec.value, rt.rng, self._class_ids)
                rt.counts["detections_swapped"] += swapped
            else:
                extra = detection_faults.false_detection(spec.value, rt.rng, self._class_ids, image_size)
                if extra is not None:
                    # First and with score 1: it wins its class in LanBLoc's one-per-class step in both perceptions
                    # (YOLO's scores are below 1; the sensor model's are 1, ties going to the first).
                    detections = [extra, *detections]
                    rt.counts["detections_added"] += 1
        return detections

    # -- the record -------------------------------------------------------------------------------------------
    def summary(self) -> list[dict[str, Any]]:
        """``summary.json``'s ``faults``: per fault its spec, target, when it became active and what it did."""
        out = []
        for rt in self.faults:
            pf = rt.planned
            d = pf.spec.to_dict()
            if pf.target is not None:
                d["landmark"] = pf.target
            if pf.patch is not None:
                d["patch"] = dict(zip(("x", "y", "heading_rad", "length_m", "width_m"), pf.patch, strict=True))
            d["active_from_s"] = None if rt.active_from_s is None else round(rt.active_from_s, 6)
            d["effect"] = {k: _rounded(v) for k, v in rt.counts.items() if not k.startswith("_")}
            out.append(d)
        return out


def _initial_counts(name: str) -> dict[str, Any]:
    if name in DETECTOR_FAULTS:
        key = {"miss": "detections_removed", "false": "detections_added", "confuse": "detections_swapped"}[name]
        return {"frames": 0, key: 0}
    return {
        "drop": {"frames": 0, "frames_dropped": 0},
        "blind": {"frames_blinded": 0},
        "slip": {"ticks_on_patch": 0, "odometry_m": 0.0, "true_m": 0.0},
        "kidnap": {"done": False},
    }.get(name, {})


def _rounded(v: Any) -> Any:
    if isinstance(v, float):
        return round(v, 6)
    if isinstance(v, list):
        return [_rounded(x) for x in v]
    return v


def _xy(p: Sequence[float]) -> str:
    return f"({p[0]:.2f}, {p[1]:.2f})"


def _patch_xy(rt: _Runtime) -> tuple[float, float]:
    return (rt.planned.patch[0], rt.planned.patch[1])


def slip_patch_outline(patch: Sequence[float]) -> np.ndarray:
    """The slip patch's rectangle (4, 2), for drawing."""
    cx, cy, heading, length, width = patch
    c, s = math.cos(heading), math.sin(heading)
    corners = [(-length / 2, -width / 2), (length / 2, -width / 2), (length / 2, width / 2), (-length / 2, width / 2)]
    return np.array([(cx + c * a - s * b, cy + s * a + c * b) for a, b in corners])
