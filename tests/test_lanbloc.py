"""LanBLoc end to end on rendered pairs, and its identity step (LandmarkIdentifier) on synthetic layouts."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from secnav.description.catalog import LANDMARK_CLASSES
from secnav.description.resources import PROJECT_ROOT as ROOT
from secnav.description.scenario import load_scenario
from secnav.episode import rig_calibration
from secnav.perception.detector import Detection
from secnav.perception.identification import (
    LanBLocConfig,
    LandmarkIdentifier,
    LandmarkRef,
    assign_identities,
    rigid_fit,
    rigid_fit_rms,
    robust_assignment,
)
from secnav.perception.lanbloc import LanBLoc
from secnav.perception.stereo import NoRange, RangeBearing
from secnav.perception.trilateration import Fix, NoFix
from secnav.world.build import build_world, start_qpos
from secnav.world.stereo_rig import StereoRig

SCENARIO = load_scenario(ROOT / "sim/scenes/battlefield.yaml")


def rotate(xy: np.ndarray, angle: float, shift) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return xy @ np.array([[c, s], [-s, c]]) + np.asarray(shift)


@settings(max_examples=60, deadline=None)
@given(
    angle=st.floats(-math.pi, math.pi),
    shift=st.tuples(st.floats(-100, 100), st.floats(-100, 100)),
    seed=st.integers(0, 10_000),
)
def test_rigid_fit_is_zero_for_the_true_layout_and_large_for_a_wrong_one(angle, shift, seed):
    rng = np.random.default_rng(seed)
    world = rng.uniform(-50, 50, (4, 2))
    body = rotate(world - np.asarray(shift), -angle, (0, 0))  # world = R body + shift
    assert rigid_fit_rms(body, world) < 1e-6
    _, got_angle, got_shift = rigid_fit(body, world)
    assert math.remainder(got_angle - angle, math.tau) == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_allclose(got_shift, shift, atol=1e-6)
    swapped = world[[1, 0, 2, 3]]
    if np.linalg.norm(world[0] - world[1]) > 10:
        assert rigid_fit_rms(body, swapped) > 1.0


def test_mirrored_layout_is_rejected():
    world = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 5.0]])
    body = world * np.array([1.0, -1.0])  # a reflection, not a rotation
    assert rigid_fit_rms(body, world) == math.inf


def test_assignment_picks_the_candidates_that_fit():
    a, b, c = LandmarkRef("a1", "x", (0.0, 0.0)), LandmarkRef("b1", "y", (20.0, 0.0)), LandmarkRef("c1", "z", (0, 15))
    decoy = LandmarkRef("a2", "x", (150.0, 40.0))
    body = rotate(np.array([a.position, b.position, c.position], dtype=float) - (5, 5), 0.3, (0, 0))
    combo, rms = assign_identities(body, [[decoy, a], [b], [c]])
    assert [lm.id for lm in combo] == ["a1", "b1", "c1"] and rms < 1e-6
    # An observation that fits nothing is set aside by the robust search.
    bad = np.vstack([body, [[400.0, 3.0]]])
    keep, combo, rms = robust_assignment(bad, [[decoy, a], [b], [c], [LandmarkRef("d1", "w", (60, 60))]], 2.0)
    assert keep == [0, 1, 2] and [lm.id for lm in combo] == ["a1", "b1", "c1"]


# --- the identifier on synthetic measurements -------------------------------------------------------------

DATABASE = [
    LandmarkRef("t1", "tower", (40.0, 10.0), 0.3),
    LandmarkRef("s1", "silo", (35.0, -12.0)),
    LandmarkRef("m1", "mast", (55.0, 2.0)),
    LandmarkRef("b1", "bunker", (25.0, 20.0), -1.0),
    LandmarkRef("t2", "tower", (190.0, 60.0)),  # same classes, far away: decoys
    LandmarkRef("s2", "silo", (-120.0, 80.0)),
]
BOUNDS = (-200.0, -200.0, 300.0, 300.0)
POSE = (10.0, 3.0, 0.15)


def seen_from(pose, lm: LandmarkRef, bearing_bias: float = 0.0) -> RangeBearing:
    """The exact range and bearing of ``lm`` from ``pose``'s point (an independent reference)."""
    dx, dy = lm.position[0] - pose[0], lm.position[1] - pose[1]
    bearing = math.remainder(math.atan2(dy, dx) - pose[2], math.tau) + bearing_bias
    return RangeBearing(math.hypot(dx, dy), bearing, 0.0, 100, 0.05)


def detect(lm: LandmarkRef, x1: float, score: float = 0.9, width: float = 40.0) -> Detection:
    return Detection(lm.cls, LANDMARK_CLASSES.index(lm.cls), (x1, 100.0, x1 + width, 200.0), score)


def test_best_per_class_keeps_the_strongest_detection_of_each_class_left_to_right():
    ident = LandmarkIdentifier(DATABASE, BOUNDS, LanBLocConfig(min_score=0.3))
    rng = np.random.default_rng(5)
    dets = [
        Detection(cls, 0, (float(x), 0.0, float(x) + 10, 10.0), float(sc))
        for cls, x, sc in zip(
            rng.choice(["tower", "silo", "mast"], 30), rng.uniform(0, 600, 30), rng.uniform(0, 1, 30), strict=True
        )
    ]
    got = ident.best_per_class(dets)
    want = []
    for cls in {d.cls for d in dets}:
        strong = [d for d in dets if d.cls == cls and d.score >= 0.3]
        if strong:
            want.append(max(strong, key=lambda d: d.score))
    assert got == sorted(want, key=lambda d: d.box[0])


def test_candidates_are_the_class_members_near_the_prior():
    ident = LandmarkIdentifier(DATABASE, BOUNDS, LanBLocConfig(prior_radius_m=80.0))
    assert {lm.id for lm in ident.candidates("tower", None)} == {"t1", "t2"}
    assert [lm.id for lm in ident.candidates("tower", POSE)] == ["t1"]
    assert [lm.id for lm in ident.candidates("tower", (150.0, 40.0, 0.0))] == ["t2"]
    assert ident.candidates("hangar", POSE) == []


def test_view_azimuth_is_the_direction_to_the_prior_in_the_landmark_frame():
    ident = LandmarkIdentifier(DATABASE, BOUNDS)
    t1 = DATABASE[0]
    for a in np.linspace(-3.0, 3.0, 7):
        prior = (t1.position[0] + 20 * math.cos(a), t1.position[1] + 20 * math.sin(a), 0.0)
        c, s = math.cos(-t1.yaw), math.sin(-t1.yaw)
        u, v = prior[0] - t1.position[0], prior[1] - t1.position[1]
        want = math.atan2(s * u + c * v, c * u - s * v)  # the prior rotated into the landmark's frame
        assert math.remainder(ident.view_azimuth([t1], prior) - want, math.tau) == pytest.approx(0.0, abs=1e-12)
    assert ident.view_azimuth([t1, DATABASE[4]], POSE) is None  # ambiguous: no single landmark
    assert ident.view_azimuth([t1], None) is None
    off = LandmarkIdentifier(DATABASE, BOUNDS, LanBLocConfig(use_view_azimuth=False))
    assert off.view_azimuth([t1], POSE) is None


@pytest.mark.parametrize("method", ["trilateration", "resection"])
def test_locate_recovers_the_pose_from_exact_measurements_among_decoys(method):
    ident = LandmarkIdentifier(DATABASE, BOUNDS, LanBLocConfig(fix_method=method))
    near = DATABASE[:4]
    dets = [detect(lm, 100.0 + 100 * k) for k, lm in enumerate(near)]
    measured = [seen_from(POSE, lm) for lm in near]
    candidates = [ident.candidates(d.cls, None) for d in dets]  # no prior: the decoys stay candidates
    got = ident.locate(dets, measured, candidates, image_width=640)
    assert isinstance(got.fix, Fix)
    assert math.dist(got.fix.position, POSE[:2]) < 1e-6
    assert math.remainder(got.heading - POSE[2], math.tau) == pytest.approx(0.0, abs=1e-9)
    assert [(o.landmark_id, o.used) for o in got.observations] == [(lm.id, True) for lm in near]


def test_locate_sets_aside_an_observation_that_fits_no_layout():
    ident = LandmarkIdentifier(DATABASE, BOUNDS)
    near = DATABASE[:4]
    dets = [detect(lm, 100.0 + 100 * k) for k, lm in enumerate(near)]
    measured = [seen_from(POSE, lm) for lm in near]
    measured[2] = RangeBearing(measured[2].range_m + 15.0, measured[2].bearing_rad, 0.0, 100, 0.05)
    measured.append(NoRange("too_few_valid", "test"))
    dets.append(detect(LandmarkRef("x", "radar", (0.0, 0.0)), 500.0))
    got = ident.locate(dets, measured, [ident.candidates(d.cls, POSE) for d in dets])
    assert isinstance(got.fix, Fix) and math.dist(got.fix.position, POSE[:2]) < 1e-6
    assert set(got.fix.landmarks) == {"t1", "s1", "b1"}
    assert [o.used for o in got.observations] == [True, True, False, True, False]


def test_heading_leaves_out_boxes_cut_by_the_side_border():
    """A box touching the image's side border has a biased bearing: left out of the heading when the image
    width is given (LanBLoc), kept without it (the sensor model), and kept when every box is cut."""
    ident = LandmarkIdentifier(DATABASE, BOUNDS)
    near = DATABASE[:4]
    bias = 0.02
    # t1's box 3 px from the border: within the margin (4 px at 640), where the detector puts boxes the border cuts
    dets = [detect(lm, x1) for lm, x1 in zip(near, (3.0, 150.0, 300.0, 450.0), strict=True)]
    measured = [seen_from(POSE, lm, bias if k == 0 else 0.0) for k, lm in enumerate(near)]
    candidates = [ident.candidates(d.cls, POSE) for d in dets]
    with_border = ident.locate(dets, measured, candidates, image_width=640)
    without = ident.locate(dets, measured, candidates, image_width=None)
    assert with_border.fix == without.fix and with_border.observations == without.observations
    assert math.remainder(with_border.heading - POSE[2], math.tau) == pytest.approx(0.0, abs=1e-9)
    assert abs(math.remainder(without.heading - POSE[2], math.tau)) > bias / 20
    right_edge = [detect(lm, 600.0) for lm in near]  # x2 = 640: every box cut, so all are used
    all_cut = ident.locate(right_edge, measured, [ident.candidates(d.cls, POSE) for d in right_edge], 640)
    assert all_cut.heading == without.heading


def test_resection_uses_the_ranges_only_of_boxes_cut_by_the_side_border():
    ident = LandmarkIdentifier(DATABASE, BOUNDS, LanBLocConfig(fix_method="resection"))
    near = DATABASE[:4]
    # t1's box 3 px from the border: within the margin (4 px at 640), where the detector puts boxes the border cuts
    dets = [detect(lm, x1) for lm, x1 in zip(near, (3.0, 150.0, 300.0, 450.0), strict=True)]
    measured = [seen_from(POSE, lm, 0.06 if k == 0 else 0.0) for k, lm in enumerate(near)]
    candidates = [ident.candidates(d.cls, POSE) for d in dets]
    with_border = ident.locate(dets, measured, candidates, image_width=640)
    assert with_border.fix.method == "resection" and with_border.fix.chi2 == pytest.approx(0.0, abs=1e-9)
    assert with_border.fix.excluded is None  # its range is used, not set aside as an outlier
    assert math.dist(with_border.fix.position, POSE[:2]) < 1e-6
    assert math.remainder(with_border.heading - POSE[2], math.tau) == pytest.approx(0.0, abs=1e-9)
    assert with_border.heading_sigma == pytest.approx(math.sqrt(with_border.fix.pose_covariance[2, 2]))
    # Without the image width the biased bearing (0.06 rad, 14 sigma) counts: t1 is left out as the outlier.
    without = ident.locate(dets, measured, candidates, image_width=None)
    assert without.fix.excluded == "t1" and math.dist(without.fix.position, POSE[:2]) < 1e-6


def test_no_fix_still_names_unambiguous_landmarks():
    ident = LandmarkIdentifier(DATABASE, BOUNDS)
    two = DATABASE[:2]
    dets = [detect(lm, 100.0 + 200 * k) for k, lm in enumerate(two)]
    got = ident.locate(dets, [seen_from(POSE, lm) for lm in two], [ident.candidates(d.cls, POSE) for d in dets])
    assert isinstance(got.fix, NoFix) and got.fix.code == "too_few" and got.heading is None
    assert [(o.landmark_id, o.used) for o in got.observations] == [("t1", False), ("s1", False)]


# --- rendered pairs -----------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def rendered():
    """A world, its rig and a renderer; yields a function pose -> (left, right, segmentation)."""
    world = build_world(SCENARIO)
    data = mujoco.MjData(world.model)
    with StereoRig(world.model) as rig:

        def render(pose):
            data.qpos[:] = start_qpos(world.model, SCENARIO, pose)
            mujoco.mj_forward(world.model, data)
            left, right = rig.render(data)
            return left, right, rig.render_segmentation(data)

        yield world, render


class SegmentationDetector:
    """Ground-truth boxes from MuJoCo's segmentation (a test detector, to check the rest of the pipeline)."""

    classes = LANDMARK_CLASSES

    def __init__(self, world, keep: int | None = None):
        self.world, self.keep, self.seg = world, keep, None

    def __call__(self, image):
        by_lm: dict[str, list[int]] = {}
        for g, lid in self.world.landmark_geoms.items():
            by_lm.setdefault(lid, []).append(g)
        dets = []
        for lid, geoms in by_lm.items():
            mask = np.isin(self.seg[..., 0], geoms) & (self.seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM))
            if mask.sum() < 200:
                continue
            ys, xs = np.nonzero(mask)
            cls = next(lm.cls for lm in SCENARIO.landmarks if lm.id == lid)
            box = (float(xs.min()), float(ys.min()), float(xs.max() + 1), float(ys.max() + 1))
            dets.append(Detection(cls, LANDMARK_CLASSES.index(cls), box, 1.0))
        dets.sort(key=lambda d: -(d.box[2] - d.box[0]) * (d.box[3] - d.box[1]))
        return dets[: self.keep] if self.keep else dets


def poses_along(path_ids, fractions):
    out = []
    for pid in path_ids:
        path = SCENARIO.path(pid)
        pts = np.array(path.points)
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        s = np.concatenate([[0], np.cumsum(seg)])
        for f in fractions:
            t = f * s[-1]
            i = min(int(np.searchsorted(s, t, side="right")) - 1, len(seg) - 1)
            d = (pts[i + 1] - pts[i]) / seg[i]
            p = pts[i] + (t - s[i]) * d
            out.append((float(p[0]), float(p[1]), math.atan2(d[1], d[0])))
    return out


def well_covered(pose) -> bool:
    """At least 3 landmarks in view within 55 m with a clear line of sight (the sensor model's rule)."""
    from secnav.perception.sensor_model import SensorModel, SensorModelParams

    model = SensorModel(SCENARIO, SensorModelParams.nominal(), rig_calibration(SCENARIO))
    return sum(1 for _, r, _ in model.visible(pose) if r < 55.0) >= 3


POSES = [
    p for p in poses_along(["pc1-p1", "pc2-p3", "pc3-p4", "pc3-p6"], np.linspace(0.05, 0.95, 7)) if well_covered(p)
][:6]


def sigma_major(cov) -> float:
    return math.sqrt(float(np.linalg.eigvalsh(np.asarray(cov)).max()))


def test_lanbloc_on_rendered_pairs_lands_within_a_metre(rendered):
    """Within 1 m at these poses along the paths, or within 3 sigma where the landmarks' layout is weak.

    Measured: single-fix errors are dominated by 1-4 % range errors (the surface-to-axis shape model) and the
    forward-only geometry; see docs/perception.md.
    """
    _, render = rendered
    lanbloc = LanBLoc.from_scenario(SCENARIO, rig=rig_calibration(SCENARIO))
    errors = []
    for pose in POSES:
        left, right, _ = render(pose)
        prior = (pose[0] + 0.7, pose[1] - 0.5, pose[2] + 0.03)
        result = lanbloc(left, right, prior=prior)
        assert isinstance(result.fix, Fix), (pose, result.fix)
        err = math.dist(result.fix.position, pose[:2])
        errors.append(err)
        assert err < max(1.0, 3 * sigma_major(result.fix.covariance)), (pose, err, result.landmarks_used)
        assert abs(math.remainder(result.heading - pose[2], math.tau)) < math.radians(3.0)
        assert set(result.timings) >= {"detect", "disparity", "ranges", "trilateration", "total"}
    assert float(np.median(errors)) < 1.0, errors


def test_ground_truth_boxes_give_the_same_accuracy(rendered):
    """With MuJoCo's own boxes the fixes are as good: the error is in the ranges, not in the detector."""
    world, render = rendered
    errors = []
    for pose in POSES:
        left, right, seg = render(pose)
        det = SegmentationDetector(world)
        det.seg = seg
        lanbloc = LanBLoc.from_scenario(SCENARIO, rig=rig_calibration(SCENARIO), detector=det)
        result = lanbloc(left, right, prior=pose)
        assert isinstance(result.fix, Fix), result.fix
        err = math.dist(result.fix.position, pose[:2])
        errors.append(err)
        assert err < max(1.0, 3 * sigma_major(result.fix.covariance)), (pose, err)
    assert float(np.median(errors)) < 1.0, errors


def test_two_landmarks_give_no_fix_with_the_reason(rendered):
    world, render = rendered
    left, right, seg = render(POSES[0])
    det = SegmentationDetector(world, keep=2)
    det.seg = seg
    lanbloc = LanBLoc.from_scenario(SCENARIO, rig=rig_calibration(SCENARIO), detector=det)
    result = lanbloc(left, right, prior=POSES[0])
    assert isinstance(result.fix, NoFix) and result.fix.code == "too_few"
    assert "at least 3" in result.fix.reason
    assert not result.ok and result.heading is None
