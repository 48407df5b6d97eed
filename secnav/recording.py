"""Rerun recordings of an episode: one :class:`Recorder` per episode, one ``rr.RecordingStream`` per recorder.

A recorder owns its own stream (application id ``"secnav"``, its own recording id: a UUID derived from the
``recording_id`` string given, or random), so episodes run in parallel, in threads or in worker processes,
never merge into one recording. Nothing here uses Rerun's global or thread-local stream.

Sinks: ``record_path`` writes an ``.rrd`` file (to a hidden ``.NAME.<id>.partial`` file next to it, renamed
to ``record_path`` by :meth:`Recorder.close`; an exception inside ``with Recorder(...)`` deletes the partial
file, so a half-written recording never sits at ``record_path``); ``connect`` streams to a viewer over gRPC
(``True``: the default ``rerun+http://127.0.0.1:9876/proxy``, a string: that URL). Both may be given
(``set_sinks(FileSink, GrpcSink)``). With neither, :attr:`Recorder.enabled` is False, no stream is created,
rerun is not even imported, and every ``log_*`` method returns at once: recording off costs nothing.

Timelines
---------
``sim_time``: simulated time, a duration in seconds; ``tick``: the control tick, a sequence. Rerun adds its
own ``log_time`` (wall clock) to every temporal row.

Entity tree (world frame: x east, y north, z up, metres; ``[S]`` static, ``[T]`` temporal)
------------------------------------------------------------------------------------------
::

    world                             [S] ViewCoordinates RIGHT_HAND_Z_UP
    world/terrain                     [S] Boxes3D: the ground slab over the scenario bounds (drawn flat)
    world/terrain/outline             [S] LineStrips3D: the bounds rectangle at z = 0.01
    world/landmarks                   [S] Cylinders3D at the landmark positions, height = landmark size or the
                                          asset's height, radius = the asset's footprint radius (scaled
                                          with the height), one colour per class, label = landmark id
    world/hazards                     [S] LineStrips3D, red closed outlines at z = 0.02, label = "id (kind)"
    world/obstacles/boxes             [S] Boxes3D, grey, yawed (box obstacles)
    world/obstacles/cylinders         [S] Cylinders3D, grey (cylinder obstacles)
    world/safe_path/reference         [S] LineStrips3D: the reference polyline (z = 0.03)
    world/safe_path/corridor          [S] LineStrips3D: the corridor polygon's exterior (and holes, if any)
    world/safe_path/hulls             [S] LineStrips3D: every segment's convex hull, closed, label = index
    world/safe_path/centroids         [S] Points3D: the hull centroids (the points guidance steers to)
    world/safe_path/active_hull       [T] LineStrips3D: the active segment's hull, highlighted (logged when
                                          the segment changes; cleared when it becomes None)
    world/rover                       [T] Transform3D of the TRUE pose (translation x, y, 0; rotation theta
                                          about z), once per tick
    world/rover/body                  [S] Boxes3D: the chassis, in the rover frame
    world/rover/camera/left           [S] Transform3D (camera in the rover frame: left camera at
                                          (camera_xy_body, mast_height_m), axes OpenCV RDF) and Pinhole
                                          (K, image size, camera_xyz RDF)
                                      [T] EncodedImage (JPEG) or Image: the left image, once per capture
    world/rover/camera/left/detections [T] Boxes2D (XYXY px), label "class 23.4 m" (or "class: no range
                                          code"), green = used in the fix, yellow = ranged but unused, grey =
                                          no range; an empty batch when nothing was detected
    world/rover/camera/left/depth     [T] DepthImage, uint16 millimetres (f B / disparity, 0 where none),
                                          meter 1.0; under the pinhole, so the 3-D view back-projects it into
                                          a point cloud; cleared when a capture has no disparity or is
                                          skipped by ``depth_every``
    world/rover/camera/right          [S] Transform3D (baseline_m to the right of the left camera), Pinhole
                                      [T] the right image, once per capture
    world/estimate                    [T] Points3D + Arrows3D: the estimated position and heading, per tick
    world/estimate/covariance         [T] LineStrips3D: the 2-sigma ellipse of the (x, y) covariance
    world/trajectory/truth            [T] LineStrips3D: one piece of the true track per tick, from the previous
                                          tick's position to this one's (a dot at the first); the views
                                          show every piece up to the cursor (their time ranges)
    world/trajectory/estimate         [T] LineStrips3D: the same for the estimate
    world/guidance/predicted          [T] Points3D: guidance's predicted position, per tick with a command
    world/fixes                       [T] Points3D: one point per LanBLoc fix; shown up to the cursor
    world/fix                         [T] Points3D: the latest fix (cleared, recursively, on a failed capture)
    world/fix/covariance              [T] LineStrips3D: its 2-sigma ellipse
    world/rover_to_landmarks          [T] LineStrips3D: from the rover's true position (at mast height) to
                                          each landmark used in the fix, label = "id r m"; empty when none
    control/v_desired, control/dtheta [T] Scalars: the guidance command (m/s, rad per tick)
    control/wheel_left, control/wheel_right [T] Scalars: the wheel speed set-points
    metrics/ape_m, metrics/margin_m   [T] Scalars: absolute position error, signed margin to the corridor edge
    log/lanbloc                       [T] TextLog per capture with a result: INFO for a fix, WARN with the
                                          no-fix reason otherwise
    log/faults                        [T] TextLog (WARN) per fault event: "[name] what it did" (docs/faults.md)
    world/faults/<i>_<name>           [T] Points3D, magenta, label = the event: where fault i acted (a moved
                                          landmark's true position, a decoy, the rover after a kidnap, the
                                          slip patch's centre); only with faults
    log/defences                      [T] TextLog per defence event (with defences on): RAIM exclusion or flag,
                                          monitor exclusion, gate fault, slow-down, stop, resume, safe stop
    world/defences/<kind>[/<landmark>] [T] Points3D (magenta): the landmark a defence excluded, or the rover
                                          where the fail-safe slowed down or stopped
    integrity/hpl_m, integrity/alert_limit_m, integrity/speed_scale [T] Scalars (with defences on): the
                                          protection level, the alert limit, the fail-safe's speed factor

Blueprint (sent as the default, so "reset blueprint" in the viewer returns to it)
---------------------------------------------------------------------------------
:func:`default_blueprint` (docs/recording.md shows it). Left half: "Map", a 3-D view of ``world`` seen from
straight above the corridor (north up, framed on the corridor's bounds; no grid, no camera entities), and under
it the time series "Position error (m)" (y 0..1), "Margin (m)" (y -0.5..margin+0.5) and tabs "Guidance",
"Wheels", "LanBLoc log". Right half: "Rover", a 3-D view whose eye follows ``world/rover/body`` from behind and
above the start pose (rover, camera frusta, depth cloud, sight lines), and under it tabs "Left camera" (image +
detections, depth excluded) / "Right camera" beside "Depth". Both 3-D views show ``world/trajectory/*`` and
``world/fixes`` from the start up to the cursor (per-entity time ranges); landmark labels are off in both (the
sight lines name the landmarks in use), hazard labels only on the map. Blueprint and selection panels start
collapsed, the time panel collapsed on ``sim_time``. Line widths are in UI points, so the map stays legible.

Cost (measured, docs/recording.md): the static map and blueprint ~130 KiB; ~0.9 KiB and ~2 ms per tick; per
640x480 capture a JPEG-80 pair ~73 KiB plus 50-120 KiB of float depth for three landmark boxes (the disparity
exists only inside the boxes; ``depth_every``/``log_depth=False`` thin or drop it). A tick costs the same at
any episode length: tracks and fixes are logged one piece at a time, never re-logged whole.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import uuid
from collections.abc import Sequence
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING, Any

import numpy as np

from secnav.description.catalog import load_manifest, scaled_footprint_radius_m
from secnav.description.rover_geometry import BODY_FROM_CAMERA, CHASSIS_HALF
from secnav.perception.trilateration import Fix

if TYPE_CHECKING:
    import rerun

    from secnav.description.scenario import Scenario
    from secnav.guidance.controller import GuidanceCommand
    from secnav.guidance.safe_path import SafePathGeometry
    from secnav.perception.results import LanBLocResult
    from secnav.perception.rig import RigCalibration

__all__ = [
    "APPLICATION_ID",
    "Recorder",
    "covariance_ellipse",
    "default_blueprint",
    "make_recording_id",
    "view",
]

APPLICATION_ID = "secnav"
DEFAULT_GRPC_URL = "rerun+http://127.0.0.1:9876/proxy"
_RECORDING_NAMESPACE = uuid.uuid5(uuid.NAMESPACE_URL, "https://github.com/secnav/recording")

# Colours (RGB).
TRUTH_COLOUR = (40, 200, 70)
ESTIMATE_COLOUR = (60, 140, 255)
FIX_COLOUR = (255, 150, 0)
FAULT_COLOUR = (230, 0, 200)  # magenta: nothing else on the map has it
HAZARD_COLOUR = (230, 30, 30)
OBSTACLE_COLOUR = (130, 130, 130)
TERRAIN_COLOUR = (96, 92, 70)
REFERENCE_COLOUR = (190, 190, 190)
CORRIDOR_COLOUR = (0, 200, 200)
HULL_COLOUR = (0, 120, 140)
ACTIVE_HULL_COLOUR = (255, 230, 0)
DEFENCE_COLOUR = (255, 0, 200)  # defence events: excluded landmarks, slow-downs, stops
PREDICTED_COLOUR = (255, 0, 255)
USED_COLOUR = (40, 220, 70)
UNUSED_COLOUR = (240, 220, 0)
NO_RANGE_COLOUR = (160, 160, 160)
LANDMARK_PALETTE = (
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
    (188, 189, 34),
    (23, 190, 207),
    (255, 187, 120),
    (152, 223, 138),
)

Pose = Sequence[float]  # (x, y, theta)


def make_recording_id(name: str | None = None) -> str:
    """A recording id: ``name`` itself if it is a UUID, a UUID5 derived from ``name`` otherwise, random for None.

    The same name always gives the same id (an episode re-run overwrites its recording in a viewer instead of
    adding one); distinct names give distinct ids.
    """
    if name is None:
        return str(uuid.uuid4())
    try:
        return str(uuid.UUID(name))
    except ValueError:
        return str(uuid.uuid5(_RECORDING_NAMESPACE, name))


def covariance_ellipse(center: Sequence[float], cov: Any, n_sigma: float = 2.0, points: int = 48) -> np.ndarray | None:
    """The ``n_sigma`` ellipse of a 2x2 (or the top-left block of a larger) covariance, as a closed polyline.

    Returns an array of shape ``(points + 1, 2)`` whose last row repeats the first, or None when the
    covariance is missing or not finite. Negative eigenvalues (round-off) are clipped to 0.
    """
    if cov is None:
        return None
    c = np.asarray(cov, dtype=float)
    if c.ndim != 2 or c.shape[0] < 2 or c.shape[1] < 2:
        raise ValueError(f"covariance must be a 2x2 (or larger square) matrix, got shape {c.shape}")
    c = c[:2, :2]
    if not np.all(np.isfinite(c)):
        return None
    c = 0.5 * (c + c.T)
    w, v = np.linalg.eigh(c)
    radii = n_sigma * np.sqrt(np.clip(w, 0.0, None))
    t = np.linspace(0.0, 2.0 * math.pi, points + 1)
    unit = np.stack([np.cos(t), np.sin(t)])  # (2, points + 1)
    out = (v @ (radii[:, None] * unit)).T + np.asarray(center, dtype=float)[:2]
    out[-1] = out[0]
    return out


def _rerun() -> tuple[ModuleType, ModuleType]:
    """Rerun, imported on first use (about 0.5 s): a run without recording never pays for it."""
    import rerun
    import rerun.blueprint

    return rerun, rerun.blueprint


HISTORY = ("world/trajectory/truth", "world/trajectory/estimate", "world/fixes")
"""Entities logged as one piece per tick or per fix, shown from the start up to the time cursor (time ranges)."""
MAP_FOV_Y_DEG = 45.0  # what the map eye's height assumes of the viewer's 3-D field of view
CHASE_OFFSET = (-7.0, 0.0, 4.5)  # the rover view's eye, in the rover's start frame: behind and above


def map_eye(bounds: Sequence[float], fov_y_deg: float = MAP_FOV_Y_DEG, aspect: float = 1.2) -> dict[str, tuple]:
    """The top-down map's eye: above the centre of ``bounds`` (xmin, ymin, xmax, ymax), high enough to show them
    all, north up. Returns ``position``, ``look_target``, ``eye_up`` for :class:`rrb.EyeControls3D`."""
    xmin, ymin, xmax, ymax = (float(v) for v in bounds)
    cx, cy = (xmin + xmax) / 2, (ymin + ymax) / 2
    half = max((ymax - ymin) / 2, (xmax - xmin) / 2 / aspect)
    height = half / math.tan(math.radians(fov_y_deg) / 2)
    # A hair south of straight down: an exactly vertical eye with a north "up" is degenerate for an orbit camera.
    return {"position": (cx, cy - 1e-3 * height, height), "look_target": (cx, cy, 0.0), "eye_up": (0.0, 1.0, 0.0)}


def chase_eye(start_pose: Sequence[float]) -> dict[str, tuple]:
    """The rover view's eye at the start: :data:`CHASE_OFFSET` in the start frame, looking at the rover."""
    x, y, th = (float(v) for v in start_pose[:3])
    dx, dy, dz = CHASE_OFFSET
    c, s = math.cos(th), math.sin(th)
    position = (x + c * dx - s * dy, y + s * dx + c * dy, dz)
    return {"position": position, "look_target": (x + 3.0 * c, y + 3.0 * s, 1.0), "eye_up": (0.0, 0.0, 1.0)}


def default_blueprint(geometry: SafePathGeometry | None = None, start_pose: Pose | None = None) -> Any:
    """The default viewer layout (see the module docstring). ``geometry`` frames the map on the corridor and
    ``start_pose`` places the rover view's eye; without them the viewer frames both itself."""
    rr, rrb = _rerun()
    left = "world/rover/camera/left"
    history = rrb.VisibleTimeRanges(
        timeline="sim_time", start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.cursor_relative()
    )
    # Labels: at map scale the landmark names bury the picture (the sight lines name the landmarks in use);
    # close to the rover the hazard names do; the path id and the hull index sit on the rover at every scale.
    # Line widths are in UI points (negative radii), so the map's thin lines stay visible at any zoom.
    path_labels = {
        path: rr.LineStrips3D.from_fields(show_labels=False)
        for path in ("world/safe_path/reference", "world/safe_path/active_hull")
    }
    map_labels = {"world/landmarks": rr.Cylinders3D.from_fields(show_labels=False)} | path_labels
    rover_labels = map_labels | {"world/hazards": rr.LineStrips3D.from_fields(show_labels=False)}
    history_overrides = {path: history for path in HISTORY}
    map_controls = None
    if geometry is not None:
        xmin, ymin, xmax, ymax = geometry.corridor.bounds
        pad = 0.15 * max(xmax - xmin, ymax - ymin) + 2.0
        map_controls = rrb.EyeControls3D(**map_eye((xmin - pad, ymin - pad, xmax + pad, ymax + pad)))
    chase = {"tracking_entity": "world/rover/body"}  # an entity with something drawn: "world/rover" is not followed
    if start_pose is not None:
        chase |= chase_eye(start_pose)
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(
                    origin="world",
                    contents=["$origin/**", "- world/rover/camera/**", "- world/terrain/outline"],
                    name="Map",
                    eye_controls=map_controls,
                    line_grid=rrb.LineGrid3D(visible=False),
                    overrides=map_labels | history_overrides,
                ),
                _time_series(rrb, geometry.margin_m if geometry is not None else 3.0),
                row_shares=[3, 1],
            ),
            rrb.Vertical(
                rrb.Spatial3DView(
                    origin="world",
                    name="Rover",
                    eye_controls=rrb.EyeControls3D(**chase),
                    overrides=rover_labels | history_overrides,
                ),
                rrb.Horizontal(
                    rrb.Tabs(
                        rrb.Spatial2DView(origin=left, contents=["$origin/**", "- $origin/depth"], name="Left camera"),
                        rrb.Spatial2DView(origin="world/rover/camera/right", name="Right camera"),
                    ),
                    rrb.Spatial2DView(origin=f"{left}/depth", name="Depth"),
                ),
                row_shares=[3, 2],
            ),
            column_shares=[1, 1],
        ),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(timeline="sim_time", state="collapsed"),
    )


def _time_series(rrb: ModuleType, margin_m: float) -> Any:
    """Errors (y 0..1 m), the margin to the corridor edge (y -0.5..margin + 0.5 m), commands and the log."""
    return rrb.Horizontal(
        rrb.TimeSeriesView(origin="metrics/ape_m", name="Position error (m)", axis_y=rrb.ScalarAxis(range=(0.0, 1.0))),
        rrb.TimeSeriesView(
            origin="metrics/margin_m", name="Margin (m)", axis_y=rrb.ScalarAxis(range=(-0.5, margin_m + 0.5))
        ),
        rrb.Tabs(
            rrb.TimeSeriesView(origin="control", contents=["$origin/v_desired", "$origin/dtheta"], name="Guidance"),
            rrb.TimeSeriesView(origin="control", contents=["$origin/wheel_left", "$origin/wheel_right"], name="Wheels"),
            rrb.TextLogView(origin="log", name="LanBLoc log"),
        ),
    )


def _closed(points: Any, z: float) -> np.ndarray:
    """``(k, 2)`` polygon vertices -> ``(k + 1, 3)`` closed strip at height ``z``."""
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    if len(p) and not np.array_equal(p[0], p[-1]):
        p = np.vstack([p, p[:1]])
    return np.column_stack([p, np.full(len(p), z)])


def _lift(points: Any, z: float) -> np.ndarray:
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    return np.column_stack([p, np.full(len(p), z)])


class Recorder:
    """Records one episode to Rerun. Use as a context manager, or call :meth:`close`.

    Parameters
    ----------
    scenario
        The :class:`~secnav.description.scenario.Scenario` (map, landmarks, hazards, obstacles, camera).
    geometry
        The safe path's geometry, from :func:`secnav.guidance.safe_path.build_safe_path`.
    rig
        The :class:`~secnav.perception.lanbloc.RigCalibration` (K, baseline, left camera on the body, image
        size); the camera height is ``scenario.camera.mast_height_m``.
    record_path
        Write an ``.rrd`` file here (its folder is created).
    connect
        Stream to a viewer: True for the default URL, a string for that gRPC URL.
    jpeg_quality
        JPEG quality of the logged images; 0 or None logs raw RGB (about 15 times larger).
    recording_id
        A name or UUID for the recording (see :func:`make_recording_id`); None: random.
    log_depth
        Log the depth image of captures that have a disparity.
    depth_every
        Log the depth of every this-many-th capture with a result only (1: all); the float depth is the
        largest item of a capture.
    """

    def __init__(
        self,
        scenario: Scenario,
        geometry: SafePathGeometry,
        rig: RigCalibration,
        *,
        record_path: str | Path | None = None,
        connect: str | bool | None = None,
        jpeg_quality: int | None = 80,
        recording_id: str | None = None,
        log_depth: bool = True,
        depth_every: int = 1,
    ) -> None:
        for name, value, low in (("depth_every", depth_every, 1),):
            if int(value) < low:
                raise ValueError(f"{name} must be >= {low}, got {value}")
        if jpeg_quality and not 1 <= int(jpeg_quality) <= 100:
            raise ValueError(f"jpeg_quality must be in 1..100 (or 0/None for raw images), got {jpeg_quality}")
        self.scenario = scenario
        self.geometry = geometry
        self.rig = rig
        self.jpeg_quality = int(jpeg_quality) if jpeg_quality else 0
        self.log_depth = bool(log_depth)
        self.depth_every = int(depth_every)
        self._captures = 0  # captures with a result
        self.recording_id = make_recording_id(recording_id)
        self.record_path = Path(record_path) if record_path is not None else None
        self.grpc_url: str | None = None
        if connect is True:
            self.grpc_url = DEFAULT_GRPC_URL
        elif isinstance(connect, str) and connect:
            self.grpc_url = connect
        self.stream: rerun.RecordingStream | None = None
        self._tmp_path: Path | None = None
        self._closed = False
        self._static_logged = False
        self._truth_xy: list[tuple[float, float]] = []
        self._estimate_xy: list[tuple[float, float]] = []
        self._last_truth: tuple[float, float, float] | None = None
        self._active_segment: int | None = None
        if self.record_path is None and self.grpc_url is None:
            return

        rr, _ = _rerun()
        self._rr = rr
        stream = rr.RecordingStream(APPLICATION_ID, recording_id=self.recording_id)
        if not stream.is_enabled():  # RERUN=off in the environment
            return
        sinks: list[Any] = []
        if self.record_path is not None:
            self.record_path.parent.mkdir(parents=True, exist_ok=True)
            self._tmp_path = self.record_path.with_name(f".{self.record_path.name}.{self.recording_id[:8]}.partial")
            sinks.append(rr.FileSink(self._tmp_path))
        if self.grpc_url is not None:
            sinks.append(rr.GrpcSink(self.grpc_url))
        paths = {p.id: p for p in scenario.safe_paths}
        start_pose = paths[geometry.path_id].start_pose if geometry.path_id in paths else None
        stream.set_sinks(*sinks, default_blueprint=default_blueprint(geometry, start_pose))
        self.stream = stream

    # ------------------------------------------------------------------------------------------
    @property
    def enabled(self) -> bool:
        """True while the recorder has a stream (a file or a viewer, and not closed)."""
        return self.stream is not None

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        self.close(discard=exc_type is not None)

    def close(self, *, discard: bool = False) -> None:
        """Flush, close the sinks and move the file to ``record_path``; ``discard`` deletes it instead.

        Idempotent.
        """
        if self._closed:
            return
        self._closed = True
        stream = self.stream
        if stream is None:
            return
        try:
            try:
                stream.flush(timeout_sec=10.0)
            except Exception as err:  # a viewer that went away must not lose the file
                print(f"secnav recording: flush incomplete: {err}", file=sys.stderr)
            stream.disconnect()  # drops the sinks: the file sink writes its footer and closes the file
        finally:
            self.stream = None
            tmp = self._tmp_path
            if tmp is not None and tmp.exists():
                if discard:
                    tmp.unlink()
                else:
                    assert self.record_path is not None
                    os.replace(tmp, self.record_path)

    # ------------------------------------------------------------------------------------------
    def _set_time(self, tick: int, t: float) -> None:
        assert self.stream is not None
        self.stream.set_time("tick", sequence=int(tick))
        self.stream.set_time("sim_time", duration=float(t))

    def log_static(self) -> None:
        """The map, the safe path, the rover body and the cameras, once (later calls do nothing)."""
        stream = self.stream
        if stream is None or self._static_logged:
            return
        self._static_logged = True
        rr = self._rr
        sc = self.scenario

        stream.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        xmin, ymin, xmax, ymax = sc.bounds
        stream.log(
            "world/terrain",
            rr.Boxes3D(
                centers=[((xmin + xmax) / 2, (ymin + ymax) / 2, -0.05)],
                half_sizes=[((xmax - xmin) / 2, (ymax - ymin) / 2, 0.05)],
                colors=[TERRAIN_COLOUR],
                fill_mode="solid",
            ),
            static=True,
        )
        corners = [(xmin, ymin), (xmax, ymin), (xmax, ymax), (xmin, ymax)]
        stream.log("world/terrain/outline", rr.LineStrips3D([_closed(corners, 0.01)], colors=[(0, 0, 0)]), static=True)

        self._log_landmarks()

        if sc.hazards:
            stream.log(
                "world/hazards",
                rr.LineStrips3D(
                    [_closed(h.outline(), 0.02) for h in sc.hazards],
                    colors=[HAZARD_COLOUR],
                    radii=[-2.0],
                    labels=[f"{h.id} ({h.kind})" for h in sc.hazards],
                ),
                static=True,
            )
        boxes = [o for o in sc.obstacles if o.shape == "box"]
        cylinders = [o for o in sc.obstacles if o.shape == "cylinder"]
        if boxes:
            stream.log(
                "world/obstacles/boxes",
                rr.Boxes3D(
                    centers=[(o.position[0], o.position[1], o.size[2] / 2) for o in boxes],
                    half_sizes=[(o.size[0] / 2, o.size[1] / 2, o.size[2] / 2) for o in boxes],
                    rotation_axis_angles=[rr.RotationAxisAngle(axis=(0, 0, 1), radians=o.yaw) for o in boxes],
                    colors=[OBSTACLE_COLOUR],
                    fill_mode="solid",
                    labels=[o.id for o in boxes],
                    show_labels=False,
                ),
                static=True,
            )
        if cylinders:
            stream.log(
                "world/obstacles/cylinders",
                rr.Cylinders3D(
                    lengths=[o.size[1] for o in cylinders],
                    radii=[o.size[0] for o in cylinders],
                    centers=[(o.position[0], o.position[1], o.size[1] / 2) for o in cylinders],
                    colors=[OBSTACLE_COLOUR],
                    fill_mode="solid",
                    labels=[o.id for o in cylinders],
                    show_labels=False,
                ),
                static=True,
            )

        self._log_safe_path()
        self._log_rig()

    def _log_landmarks(self) -> None:
        assert self.stream is not None
        rr = self._rr
        lms = self.scenario.landmarks
        if not lms:
            return
        manifest = load_manifest()
        lengths, radii, centers, colours = [], [], [], []
        for lm in lms:
            asset = manifest[lm.cls]
            h = asset.height_m if lm.size is None else float(lm.size)
            lengths.append(h)
            radii.append(scaled_footprint_radius_m(lm.cls, lm.size))
            centers.append((lm.position[0], lm.position[1], h / 2))
            colours.append(LANDMARK_PALETTE[asset.index % len(LANDMARK_PALETTE)])
        self.stream.log(
            "world/landmarks",
            rr.Cylinders3D(
                lengths=lengths,
                radii=radii,
                centers=centers,
                colors=colours,
                labels=[lm.id for lm in lms],
                show_labels=True,
            ),
            static=True,
        )

    def _log_safe_path(self) -> None:
        assert self.stream is not None
        rr = self._rr
        g = self.geometry
        log = self.stream.log
        log(
            "world/safe_path/reference",
            rr.LineStrips3D([_lift(g.reference, 0.03)], colors=[REFERENCE_COLOUR], radii=[-1.0], labels=[g.path_id]),
            static=True,
        )
        corridor = g.corridor
        rings = [_lift(np.asarray(corridor.exterior.coords), 0.03)]
        rings += [_lift(np.asarray(r.coords), 0.03) for r in corridor.interiors]
        log("world/safe_path/corridor", rr.LineStrips3D(rings, colors=[CORRIDOR_COLOUR], radii=[-1.5]), static=True)
        segments = list(g.segments)
        if segments:
            log(
                "world/safe_path/hulls",
                rr.LineStrips3D(
                    [_closed(s.hull, 0.03) for s in segments],
                    colors=[HULL_COLOUR],
                    radii=[-0.75],
                    labels=[str(s.index) for s in segments],
                    show_labels=False,
                ),
                static=True,
            )
            log(
                "world/safe_path/centroids",
                rr.Points3D(_lift([s.centroid for s in segments], 0.03), colors=[HULL_COLOUR], radii=[0.12]),
                static=True,
            )

    def _log_rig(self) -> None:
        assert self.stream is not None
        rr = self._rr
        rig = self.rig
        log = self.stream.log
        hx, hy, hz = CHASSIS_HALF
        z0 = self.scenario.rover.wheel_radius_m
        log(
            "world/rover/body",
            rr.Boxes3D(centers=[(0.0, 0.0, z0)], half_sizes=[(hx, hy, hz)], colors=[TRUTH_COLOUR], fill_mode="solid"),
            static=True,
        )
        cx, cy = rig.camera_xy_body
        mast = self.scenario.camera.mast_height_m
        w, h = rig.image_size
        for name, y in (("left", cy), ("right", cy - rig.baseline_m)):
            path = f"world/rover/camera/{name}"
            log(path, rr.Transform3D(translation=(cx, y, mast), mat3x3=BODY_FROM_CAMERA), static=True)
            log(
                path,
                rr.Pinhole(
                    image_from_camera=np.asarray(rig.K, dtype=float),
                    resolution=(w, h),
                    camera_xyz=rr.ViewCoordinates.RDF,
                    image_plane_distance=1.0,
                ),
                static=True,
            )

    # ------------------------------------------------------------------------------------------
    def log_tick(
        self,
        tick: int,
        t: float,
        truth: Pose,
        estimate: Sequence[float],
        estimate_cov: np.ndarray | None = None,
        command: GuidanceCommand | None = None,
        wheel_speeds: Sequence[float] | None = None,
        ape_m: float | None = None,
        margin_m: float | None = None,
    ) -> None:
        """One control tick: true pose, estimate (+ covariance), active hull, command, wheels, errors.

        ``estimate`` is the estimator's state (x, y, theta, ...) and ``estimate_cov`` its covariance (the
        (x, y) block is drawn); ``command`` guidance's decision (its segment is the active hull, its
        ``predicted`` position is drawn); ``wheel_speeds`` the ``(left, right)`` set-points.
        """
        stream = self.stream
        if stream is None:
            return
        rr = self._rr
        self._set_time(tick, t)
        x, y, th = (float(v) for v in truth[:3])
        ex, ey, eth = (float(v) for v in estimate[:3])
        self._last_truth = (x, y, th)
        stream.log(
            "world/rover",
            rr.Transform3D(
                translation=(x, y, 0.0), rotation_axis_angle=rr.RotationAxisAngle(axis=(0, 0, 1), radians=th)
            ),
        )
        stream.log(
            "world/estimate",
            rr.Points3D([(ex, ey, 0.1)], colors=[ESTIMATE_COLOUR], radii=[0.12]),
            rr.Arrows3D(
                origins=[(ex, ey, 0.1)], vectors=[(math.cos(eth), math.sin(eth), 0.0)], colors=[ESTIMATE_COLOUR]
            ),
        )
        ellipse = covariance_ellipse((ex, ey), estimate_cov)
        if ellipse is not None:
            stream.log(
                "world/estimate/covariance",
                rr.LineStrips3D([_lift(ellipse, 0.1)], colors=[ESTIMATE_COLOUR], radii=[-1.5]),
            )

        # Above the fixes (z 0.15): seen from the map's eye, the tracks are drawn over the cloud of fixes.
        self._log_track("truth", self._truth_xy, (x, y), 0.2, TRUTH_COLOUR)
        self._log_track("estimate", self._estimate_xy, (ex, ey), 0.21, ESTIMATE_COLOUR)

        segment_index = command.segment if command is not None else None
        if segment_index != self._active_segment:
            self._active_segment = segment_index
            if segment_index is None:
                stream.log("world/safe_path/active_hull", rr.Clear(recursive=False))
            else:
                hull = self.geometry.segments[segment_index].hull
                stream.log(
                    "world/safe_path/active_hull",
                    rr.LineStrips3D(
                        [_closed(hull, 0.05)], colors=[ACTIVE_HULL_COLOUR], radii=[-2.5], labels=[str(segment_index)]
                    ),
                )

        if command is not None:
            stream.log("control/v_desired", rr.Scalars(float(command.v_desired)))
            stream.log("control/dtheta", rr.Scalars(float(command.dtheta)))
            px, py = (float(v) for v in command.predicted)
            stream.log("world/guidance/predicted", rr.Points3D([(px, py, 0.1)], colors=[PREDICTED_COLOUR], radii=[0.1]))
        if wheel_speeds is not None:
            stream.log("control/wheel_left", rr.Scalars(float(wheel_speeds[0])))
            stream.log("control/wheel_right", rr.Scalars(float(wheel_speeds[1])))
        if ape_m is not None:
            stream.log("metrics/ape_m", rr.Scalars(float(ape_m)))
        if margin_m is not None:
            stream.log("metrics/margin_m", rr.Scalars(float(margin_m)))

    def _log_track(
        self, name: str, track: list[tuple[float, float]], xy: tuple[float, float], z: float, colour: tuple
    ) -> None:
        """One piece of a track per tick, from the previous point to ``xy`` (a dot at the first tick); the views
        show every piece up to the cursor through their time ranges, so a tick costs the same at any length."""
        assert self.stream is not None
        previous = track[-1] if track else xy
        track.append(xy)
        self.stream.log(
            f"world/trajectory/{name}",
            self._rr.LineStrips3D([_lift([previous, xy], z)], colors=[colour], radii=[-2.0]),
        )

    # ------------------------------------------------------------------------------------------
    def log_integrity(
        self, tick: int, t: float, hpl_m: float, alert_limit_m: float, speed_scale: float, events: Sequence[Any] = ()
    ) -> None:
        """The defences (secnav.defences) this tick: protection level, alert limit and speed factor as scalars; each
        event (detection, exclusion, slow-down, stop) as a TextLog, and a marker at the landmark it concerns (an
        exclusion) or at the rover (a slow-down or stop)."""
        stream = self.stream
        if stream is None:
            return
        rr = self._rr
        self._set_time(tick, t)
        for name, value in (("hpl_m", hpl_m), ("alert_limit_m", alert_limit_m), ("speed_scale", speed_scale)):
            if math.isfinite(value):
                stream.log(f"integrity/{name}", rr.Scalars(float(value)))
        for ev in events:
            level = "INFO" if ev.kind in ("resume", "slow_down") else "WARN"
            stream.log("log/defences", rr.TextLog(f"[{ev.kind}] {ev.text}", level=level))
            if ev.position is not None:
                x, y = ev.position
                stream.log(
                    f"world/defences/{ev.kind}/{ev.landmark}",
                    rr.Points3D(
                        [(x, y, 3.0)], colors=[DEFENCE_COLOUR], radii=[1.5], labels=[f"{ev.kind} {ev.landmark}"]
                    ),
                )
            elif self._last_truth is not None:
                x, y, _ = self._last_truth
                stream.log(
                    f"world/defences/{ev.kind}",
                    rr.Points3D([(x, y, 0.5)], colors=[DEFENCE_COLOUR], radii=[0.5], labels=[ev.kind]),
                )

    # ------------------------------------------------------------------------------------------
    def log_capture(
        self,
        tick: int,
        t: float,
        left: np.ndarray | None,
        right: np.ndarray | None,
        result: LanBLocResult | None = None,
        truth: Pose | None = None,
    ) -> None:
        """One stereo capture: both images (JPEG), and with a LanBLoc ``result`` its detections, depth, fix.

        ``left``/``right`` are (H, W, 3) uint8 RGB, or None (the ``model`` perception mode renders nothing).
        ``truth`` is the rover's true pose for the rover-to-landmark lines (default: the last ``log_tick``'s).
        """
        stream = self.stream
        if stream is None:
            return
        rr = self._rr
        self._set_time(tick, t)
        for name, img in (("left", left), ("right", right)):
            if img is not None:
                stream.log(f"world/rover/camera/{name}", self._image(img))
        if result is None:
            return
        first_of_depth_period = self._captures % self.depth_every == 0
        self._captures += 1
        used = self._log_detections(result)
        left_path = "world/rover/camera/left"
        if self.log_depth:
            if result.disparity is not None and first_of_depth_period:
                stream.log(f"{left_path}/depth", rr.DepthImage(self._depth(result.disparity), meter=1000.0))
            else:  # no stale depth under a newer image (the 3-D view would draw it at the new pose)
                stream.log(f"{left_path}/depth", rr.Clear(recursive=False))
        self._log_fix(result, used)
        pose = tuple(float(v) for v in truth[:3]) if truth is not None else self._last_truth
        self._log_sight_lines(pose if result.ok else None, used)

    def _log_detections(self, result: LanBLocResult) -> list[tuple[str, float | None]]:
        """The detection boxes; returns the (landmark id, range) of each observation used in the fix."""
        assert self.stream is not None
        rr = self._rr
        labels, boxes, colours, used = [], [], [], []
        for obs in result.observations:
            det = obs.detection
            meas = obs.measurement
            range_m = getattr(meas, "range_m", None)  # of RangeBearing | NoRange, only a RangeBearing has one
            if range_m is not None:
                labels.append(f"{det.cls} {range_m:.1f} m")
                colours.append(USED_COLOUR if obs.used else UNUSED_COLOUR)
            else:
                labels.append(f"{det.cls}: {meas.code or 'no range'}")
                colours.append(NO_RANGE_COLOUR)
            boxes.append(tuple(float(b) for b in det.box))
            if obs.used and obs.landmark_id is not None:
                used.append((obs.landmark_id, range_m))
        self.stream.log(
            "world/rover/camera/left/detections",
            rr.Boxes2D(
                array=np.asarray(boxes, dtype=float).reshape(-1, 4),
                array_format=rr.Box2DFormat.XYXY,
                labels=labels,
                colors=colours,
                show_labels=True,
            ),
        )
        return used

    def log_fault_event(
        self,
        tick: int,
        t: float,
        index: int,
        name: str,
        text: str,
        point: Sequence[float] | None = None,
    ) -> None:
        """One event of fault ``index`` (``secnav.faults.FaultEvent``): a WARN line under ``log/faults`` and, when
        it happened somewhere, a marked point under ``world/faults/<index>_<name>`` (the latest one shown)."""
        if self.stream is None:
            return
        rr = self._rr
        self._set_time(tick, t)
        self.stream.log("log/faults", rr.TextLog(f"[{name}] {text}", level="WARN"))
        if point is not None:
            self.stream.log(
                f"world/faults/{index}_{name}",
                rr.Points3D(
                    [(float(point[0]), float(point[1]), 0.5)],
                    colors=[FAULT_COLOUR],
                    radii=[-7.0],
                    labels=[f"{name}: {text}"],
                    show_labels=True,
                ),
            )

    def _log_fix(self, result: LanBLocResult, used: list[tuple[str, float | None]]) -> None:
        stream = self.stream
        assert stream is not None
        rr = self._rr
        mode = result.mode
        if isinstance(result.fix, Fix):
            fix = result.fix
            fx, fy = float(fix.x), float(fix.y)
            # One point (and ellipse) per fix under world/fixes: the views' time ranges show them all so far.
            stream.log("world/fixes", rr.Points3D([(fx, fy, 0.15)], colors=[FIX_COLOUR], radii=[-1.5]))
            stream.log("world/fix", rr.Points3D([(fx, fy, 0.15)], colors=[FIX_COLOUR], radii=[-5.0]))
            ellipse = covariance_ellipse((fx, fy), fix.covariance)
            if ellipse is not None:
                strip = [_lift(ellipse, 0.15)]
                stream.log("world/fix/covariance", rr.LineStrips3D(strip, colors=[FIX_COLOUR], radii=[-1.5]))
                ids = ", ".join(lid for lid, _ in used)
            stream.log("log/lanbloc", rr.TextLog(f"fix ({fx:.2f}, {fy:.2f}) from {ids} [{mode}]", level="INFO"))
        else:
            stream.log("world/fix", rr.Clear(recursive=True))
            reason = result.fix.reason or "no fix"
            stream.log("log/lanbloc", rr.TextLog(f"no fix: {reason} [{mode}]", level="WARN"))

    def _log_sight_lines(self, pose: Pose | None, used: list[tuple[str, float | None]]) -> None:
        """Lines from the rover at ``pose`` to the landmarks of the fix; an empty batch without a pose (no fix)."""
        assert self.stream is not None
        strips, strip_labels = [], []
        if pose is not None:
            z = self.scenario.camera.mast_height_m
            for lid, range_m in used:
                try:
                    lm = self.scenario.landmark(lid)
                except KeyError:
                    continue
                strips.append([(pose[0], pose[1], z), (lm.position[0], lm.position[1], z)])
                strip_labels.append(f"{lid} {range_m:.1f} m" if range_m is not None else lid)
        self.stream.log(
            "world/rover_to_landmarks",
            self._rr.LineStrips3D(strips, colors=[USED_COLOUR], radii=[-1.5], labels=strip_labels),
        )

    def _image(self, img: np.ndarray) -> Any:
        rr = self._rr
        a = np.asarray(img)
        if a.dtype != np.uint8 or a.ndim != 3 or a.shape[2] != 3:
            raise ValueError(f"images must be (H, W, 3) uint8 RGB, got {a.dtype} {a.shape}")
        image = rr.Image(a, color_model="RGB")
        return image.compress(jpeg_quality=self.jpeg_quality) if self.jpeg_quality else image

    def _depth(self, disparity: np.ndarray) -> np.ndarray:
        """Depth in millimetres, uint16 (0 = none): half the bytes of float32 metres, and the stereo's own
        resolution at 60 m is ~0.3 m, so nothing is lost; beyond 65.5 m (past the detection range) is 0."""
        d = np.asarray(disparity, dtype=np.float32)
        fb = np.float32(float(self.rig.K[0][0]) * float(self.rig.baseline_m))
        depth = np.zeros(d.shape, dtype=np.uint16)
        ok = np.isfinite(d) & (d > 0)
        mm = 1000.0 * fb / d[ok]
        depth[ok] = np.where(mm < 65535.0, np.round(mm), 0).astype(np.uint16)
        return depth


def web_command(path: str | Path, web_port: int = 9090, grpc_port: int = 9876) -> tuple[list[str], str]:
    """The command that serves ``path`` to browsers (``rerun --serve-web``) and the URL a browser opens."""
    cmd = [sys.executable, "-m", "rerun", "--serve-web", str(path), "--web-viewer-port", str(web_port)]
    cmd += ["--port", str(grpc_port)]
    url = f"http://127.0.0.1:{web_port}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{grpc_port}%2Fproxy"
    return cmd, url


def view(path: str | Path, *, web: bool = False, web_port: int = 9090, grpc_port: int = 9876) -> int:
    """``secnav view FILE.rrd``: open the recording in the Rerun viewer, or say how to where there is no display.

    With ``$DISPLAY`` or ``$WAYLAND_DISPLAY`` set, runs the viewer of the installed rerun-sdk
    (``python -m rerun FILE``) and returns its exit status when it closes. Otherwise prints one line on how to
    open the file and returns 0. ``web``: serve the file to a browser instead (``rerun --serve-web``: the web
    viewer over HTTP on ``web_port``, the data over gRPC on ``grpc_port``), print the URL, and run until
    interrupted. A missing file prints an error on stderr and returns 2.
    """
    p = Path(path)
    if not p.is_file():
        print(f"secnav view: error: no such recording: {p}", file=sys.stderr)
        return 2
    if web:
        cmd, url = web_command(p, web_port, grpc_port)
        print(f"serving {p} to browsers: open {url}")
        print(
            f"  from another machine: ssh -L {web_port}:localhost:{web_port} -L {grpc_port}:localhost:{grpc_port} HOST"
        )
        print("  Ctrl-C stops it", flush=True)
        try:
            return subprocess.call(cmd)
        except KeyboardInterrupt:
            return 0
    if os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"):
        return subprocess.call([sys.executable, "-m", "rerun", str(p)])
    print(
        f"no display here: open it with `rerun {p}` on a machine with a display, "
        f"or serve it to a browser with `secnav view --web {p}` (`rerun --serve-web {p}`)"
    )
    return 0
