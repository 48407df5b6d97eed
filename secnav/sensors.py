"""The rover's perception sensors, one per perception mode: what :class:`secnav.env.RoverTask` is given.

- :class:`RenderedStereo` (``rendered``): the MuJoCo stereo rig; observation ``left`` and ``right``, the
  (H, W, 3) uint8 pair rendered on capture ticks (and held in between). The navigator runs LanBLoc on it.
- :class:`ModelSensor` (``model``): the statistical LanBLoc model fed with the true pose, standing in for
  rendering and the real pipeline; observation ``fix_ok``, ``fix_xy``, ``fix_cov``, ``fix_heading``,
  ``fix_heading_sigma`` (False and NaN on ticks without a fix, and on every non-capture tick); and the landmarks
  that fix used, for ``ekf-landmarks``, in arrays padded to the map's size N: ``lm_count`` (how many are
  filled; ``lm_ranged``: how many with the identified and ranged landmarks the fix did not use after them, also
  on a capture without a fix), ``lm_index`` (N,) (each one's index in the landmark database, -1 in the
  padding), ``lm_range_m``, ``lm_bearing_rad`` (from the rover's reference point) and ``lm_sigma_m`` (the
  reported range sigma; NaN pads); and the fix's RAIM test (``fix_raim``, ``fix_raim_excluded``,
  ``fix_raim_chi2``, ``fix_raim_dof``, ``fix_raim_threshold``; 0 / -1 / NaN when it is off, see :func:`_raim_entries`).

Both also declare ``frame_lost`` (always False here: a capture whose frame was lost, which the ``drop`` fault of
:mod:`secnav.faults` sets). Both satisfy the :class:`secnav.env.Sensor` protocol: an observation spec,
observation entries per tick, the wall time they spend (``timings``) and a ``close``.
"""

from __future__ import annotations

import time
from collections.abc import Mapping

import mujoco
import numpy as np
from dm_control import mujoco as dm_mujoco
from dm_env import specs

from secnav.env import true_pose
from secnav.perception.detection_faults import DetectionEdit
from secnav.perception.results import LanBLocResult
from secnav.perception.sensor_model import SensorModel
from secnav.perception.stereo import RangeBearing
from secnav.world.stereo_rig import StereoRig


class RenderedStereo:
    """The rover's stereo pair, rendered from the physics on capture ticks (a renderer: call :meth:`close`).

    ``model`` must be the model the environment's physics runs on (``world.model``).
    """

    last_result: LanBLocResult | None = None  # the pair is localised by the navigator, not here

    def __init__(self, model: mujoco.MjModel) -> None:
        self._rig = StereoRig(model)
        self._images: tuple[np.ndarray, np.ndarray] | None = None
        self._render_s = 0.0

    @property
    def timings(self) -> Mapping[str, float]:
        return {"render": self._render_s}

    def observation_spec(self) -> Mapping[str, specs.Array]:
        shape = (self._rig.height, self._rig.width, 3)
        return {
            "left": specs.Array(shape, np.uint8, "left"),
            "right": specs.Array(shape, np.uint8, "right"),
            "frame_lost": _FRAME_LOST,
        }

    def reset(self, physics: dm_mujoco.Physics) -> None:
        if physics.model.ptr is not self._rig.model:
            raise ValueError("RenderedStereo was built on another model than the environment's physics runs on")
        self._images = None

    def observe(self, physics: dm_mujoco.Physics, capture: bool) -> Mapping[str, np.ndarray]:
        # Between captures the observation holds the last pair: the spec asks for images on every tick.
        if capture or self._images is None:
            t0 = time.perf_counter()
            self._images = self._rig.render(physics.data.ptr)
            self._render_s += time.perf_counter() - t0
        left, right = self._images
        return {"left": left, "right": right, "frame_lost": np.bool_(False)}

    def close(self) -> None:
        self._rig.close()


class ModelSensor:
    """The sensor model (:class:`~secnav.perception.sensor_model.SensorModel`) as a sensor: a fix per capture.

    It reads the true pose from the physics, as a real sensor "reads" the world; the navigator sees only the
    fix fields. ``rng`` is the episode's generator: the sensor draws from its own child,
    ``rng.spawn(1)[0]``, taken here, so its draws and the gyro's never interleave. The episode builds it
    before anything else spawns from ``rng`` (the seeding of docs/design.md depends on it).
    """

    def __init__(self, sensor_model: SensorModel, rng: np.random.Generator) -> None:
        self.sensor_model = sensor_model
        self._rng = rng.spawn(1)[0]
        self._index = {lm.id: i for i, lm in enumerate(sensor_model.landmarks)}
        self._model_s = 0.0
        self.last_result: LanBLocResult | None = None
        # Detector faults (secnav.faults) applied to the model's detections; None: none.
        self.edit: DetectionEdit | None = None

    @property
    def timings(self) -> Mapping[str, float]:
        return {"sensor_model": self._model_s}

    def observation_spec(self) -> Mapping[str, specs.Array]:
        return {
            "fix_ok": specs.Array((), np.bool_, "fix_ok"),
            "fix_xy": specs.Array((2,), np.float64, "fix_xy"),
            "fix_cov": specs.Array((2, 2), np.float64, "fix_cov"),
            "fix_heading": specs.Array((), np.float64, "fix_heading"),
            "fix_heading_sigma": specs.Array((), np.float64, "fix_heading_sigma"),
            "lm_count": specs.Array((), np.int64, "lm_count"),
            "lm_ranged": specs.Array((), np.int64, "lm_ranged"),
            **{k: specs.Array((), dt, k) for k, dt in _RAIM.items()},
            **{k: specs.Array((len(self._index),), dt, k) for k, dt in _LM_ARRAYS.items()},
            "frame_lost": _FRAME_LOST,
        }

    def reset(self, physics: dm_mujoco.Physics) -> None:
        self.last_result = None

    def observe(self, physics: dm_mujoco.Physics, capture: bool) -> Mapping[str, np.ndarray]:
        self.last_result = None
        if capture:
            t0 = time.perf_counter()
            pose = true_pose(physics)
            # The true pose as the identity prior: the model stands for a pipeline whose identities are right.
            self.last_result = self.sensor_model.observe(pose, self._rng, prior=pose, edit=self.edit)
            self._model_s += time.perf_counter() - t0
        entries = {
            **_fix_entries(self.last_result),
            **_landmark_entries(self.last_result, self._index),
            **_raim_entries(self.last_result, self._index),
        }
        return {**entries, "frame_lost": np.bool_(False)}

    def empty_entries(self) -> dict[str, np.ndarray]:
        """The observation of a capture that saw nothing (a lost frame): no fix, no landmarks."""
        self.last_result = None
        return {
            **_fix_entries(None),
            **_landmark_entries(None, self._index),
            **_raim_entries(None, self._index),
        }

    def close(self) -> None:
        pass


# Whether this capture's frame was lost (always False here; the `drop` fault of secnav.faults sets it).
_FRAME_LOST = specs.Array((), np.bool_, "frame_lost")
_LM_ARRAYS = {"lm_index": np.int64, "lm_range_m": np.float64, "lm_bearing_rad": np.float64, "lm_sigma_m": np.float64}


def _landmark_entries(result: LanBLocResult | None, index: Mapping[str, int]) -> dict[str, np.ndarray]:
    """The landmarks the fix used (``lm_count``), then the other identified and ranged ones (up to
    ``lm_ranged`` in all: what the fix step was given, for the range-scale defence), padded to the map's size."""
    n = len(index)
    out = {k: np.full(n, -1 if dt is np.int64 else np.nan, dtype=dt) for k, dt in _LM_ARRAYS.items()}
    ranged = []
    if result is not None:
        ranged = [o for o in result.observations if o.landmark_id is not None and o.landmark_id in index]
        ranged = [o for o in ranged if isinstance(o.measurement, RangeBearing)]
    used = [o for o in ranged if o.used] if result is not None and result.ok else []
    taken = {id(o) for o in used}
    rows = (used + [o for o in ranged if id(o) not in taken])[:n]
    for i, o in enumerate(rows):
        m = o.measurement
        out["lm_index"][i] = index[o.landmark_id]
        out["lm_range_m"][i], out["lm_bearing_rad"][i], out["lm_sigma_m"][i] = m.range_m, m.bearing_rad, m.sigma_m
    return {"lm_count": np.int64(min(len(used), n)), "lm_ranged": np.int64(len(rows)), **out}


_RAIM = {
    "fix_raim": np.int64,
    "fix_raim_excluded": np.int64,
    "fix_raim_chi2": np.float64,
    "fix_raim_dof": np.float64,
    "fix_raim_threshold": np.float64,
}


def _raim_entries(result: LanBLocResult | None, index: Mapping[str, int]) -> dict[str, np.ndarray]:
    """The fix's RAIM test (LanBLocConfig.raim_alpha): ``fix_raim`` 0 untested, 1 consistent, 2 one landmark
    excluded (``fix_raim_excluded``: its database index), 3 inconsistent and flagged (no fix); its chi2, dof and
    threshold (NaN when untested)."""
    outcome = getattr(result.fix, "raim", None) if result is not None else None
    if outcome is None:
        code, excluded, chi2, dof, thr = 0, -1, np.nan, np.nan, np.nan
    else:
        code = 3 if outcome.flagged else 2 if outcome.excluded is not None else 1
        excluded = index.get(outcome.excluded, -1) if outcome.excluded is not None else -1
        chi2, dof, thr = outcome.chi2, outcome.dof, outcome.threshold
    return {
        "fix_raim": np.int64(code),
        "fix_raim_excluded": np.int64(excluded),
        "fix_raim_chi2": np.float64(chi2),
        "fix_raim_dof": np.float64(dof),
        "fix_raim_threshold": np.float64(thr),
    }


def _fix_entries(result: LanBLocResult | None) -> dict[str, np.ndarray]:
    ok, xy, cov, heading, heading_sigma = False, np.full(2, np.nan), np.full((2, 2), np.nan), np.nan, np.nan
    if result is not None and result.ok:
        ok, xy, cov = True, np.array(result.fix.position), np.array(result.fix.covariance)
        if result.heading is not None:
            heading, heading_sigma = result.heading, result.heading_sigma
    return {
        "fix_ok": np.bool_(ok),
        "fix_xy": xy,
        "fix_cov": cov,
        "fix_heading": np.float64(heading),
        "fix_heading_sigma": np.float64(heading_sigma),
    }
