"""Per-class range-sigma factors (secnav.perception.range_sigma): the fit against its defining property, the
loader's errors, and landmark_range applying the factor to the stereo part only."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from secnav.perception import stereo
from secnav.perception.range_sigma import fit_factor, load_range_sigma


def _rms(e, s, o, k):
    return float(np.sqrt(np.mean((e / np.hypot(k * s, o)) ** 2)))


@settings(max_examples=60, deadline=None)
@given(
    k_true=st.floats(1.0, 6.0),
    off_share=st.floats(0.0, 2.0),
    n=st.integers(50, 400),
    seed=st.integers(0, 2**31 - 1),
)
def test_the_fitted_factor_makes_the_rms_of_error_over_sigma_one(k_true, off_share, n, seed):
    rng = np.random.default_rng(seed)
    s = rng.uniform(0.05, 1.0, n)
    o = off_share * rng.uniform(0.0, 0.3, n)
    e = rng.normal(0.0, 1.0, n) * np.hypot(k_true * s, o)
    k = fit_factor(e, s, o)
    assert k >= 1.0
    if _rms(e, s, o, 1.0) > 1.0:
        assert _rms(e, s, o, k) == pytest.approx(1.0, abs=1e-6)
    else:
        assert k == 1.0  # never below 1: a pessimistic sigma is kept


def test_a_known_factor_is_recovered_by_hand():
    # Every error exactly 3 stereo sigmas, no offset part: RMS(e / (k s)) = 3 / k = 1 at k = 3.
    s = np.array([0.1, 0.5, 2.0])
    assert fit_factor(3.0 * s, s, np.zeros(3)) == pytest.approx(3.0, rel=1e-8)
    # With an offset part: e = 5, s = 3, o = 4 -> hypot(3k, 4) = 5 at k = 1; e = 13: hypot(3k, 4) = 13 at k = sqrt(17).
    assert fit_factor(np.array([5.0]), np.array([3.0]), np.array([4.0])) == 1.0
    assert fit_factor(np.array([13.0]), np.array([3.0]), np.array([4.0])) == pytest.approx(math.sqrt(17.0), rel=1e-8)


@pytest.mark.parametrize(
    "args",
    [
        (np.array([]), np.array([]), np.array([])),
        (np.array([1.0]), np.array([1.0, 2.0]), np.array([0.0])),
        (np.array([np.nan]), np.array([1.0]), np.array([0.0])),
        (np.array([1.0]), np.array([0.0]), np.array([0.0])),
        (np.array([1.0]), np.array([1.0]), np.array([-0.1])),
    ],
)
def test_fit_factor_refuses_bad_input(args):
    with pytest.raises(ValueError, match="fit_factor needs"):
        fit_factor(*args)


def _write(tmp_path, data) -> str:
    p = tmp_path / "range_sigma.json"
    p.write_text(json.dumps(data), encoding="utf-8")
    return str(p)


def test_the_loader_picks_the_resolution_and_a_missing_file_gives_no_factors(tmp_path):
    assert load_range_sigma(tmp_path / "none.json") == {}
    path = _write(
        tmp_path,
        {
            "fits": [
                {"resolution": [640, 480], "classes": {"mast": {"factor": 2.0}, "tank": {"factor": 1.0}}},
                {"resolution": [320, 240], "classes": {"mast": {"factor": 3.5}}},
            ]
        },
    )
    assert load_range_sigma(path) == {"mast": 2.0, "tank": 1.0}
    assert load_range_sigma(path, (320, 240)) == {"mast": 3.5}
    assert load_range_sigma(path, (400, 300)) == {"mast": 3.5}  # closest height: 240
    assert load_range_sigma(path, (800, 400)) == {"mast": 2.0, "tank": 1.0}  # closest height: 480


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({}, r"'fits' must be a non-empty list"),
        ({"fits": []}, r"'fits' must be a non-empty list"),
        ({"fits": [{"resolution": [640], "classes": {}}]}, r"fits\[0\]\.resolution must be \[width, height\]"),
        ({"fits": [{"resolution": [640, 480]}]}, r"fits\[0\]\.classes must be an object"),
        (
            {"fits": [{"resolution": [640, 480], "classes": {"mast": {"factor": 0.5}}}]},
            r"fits\[0\]\.classes\.mast\.factor must be a number in \[1, 100\], got 0\.5",
        ),
        (
            {"fits": [{"resolution": [640, 480], "classes": {"mast": {"factor": "2"}}}]},
            r"fits\[0\]\.classes\.mast\.factor must be a number in \[1, 100\], got '2'",
        ),
        (
            {"fits": [{"resolution": [640, 480], "classes": {"mast": {"factor": True}}}]},
            r"fits\[0\]\.classes\.mast\.factor must be a number",
        ),
        ({"fits": [{"resolution": [640, 480], "classes": {"mast": {"factor": 101}}}]}, r"got 101"),
        (
            {"fits": [{"resolution": [640, 480], "classes": {"zeppelin": {"factor": 2.0}}}]},
            r"fits\[0\]\.classes has unknown class 'zeppelin'",
        ),
    ],
)
def test_the_loader_names_the_file_and_the_field(tmp_path, data, message):
    path = _write(tmp_path, data)
    with pytest.raises(ValueError, match=message) as err:
        load_range_sigma(path, classes={"mast": 1, "tank": 1})
    assert str(path) in str(err.value)


def test_the_loader_refuses_a_file_that_is_not_json(tmp_path):
    p = tmp_path / "range_sigma.json"
    p.write_text("{", encoding="utf-8")
    with pytest.raises(ValueError, match="not JSON"):
        load_range_sigma(p)


def test_landmark_range_multiplies_the_stereo_part_only():
    # A flat disparity patch: every pixel at disparity d, so the surface range is f B / d exactly.
    K = np.array([[400.0, 0.0, 160.0], [0.0, 400.0, 120.0], [0.0, 0.0, 1.0]])
    disp = np.full((240, 320), 4.0, dtype=np.float32)
    box = (140.0, 60.0, 180.0, 180.0)
    cfg = stereo.StereoConfig(size_tolerance=None)
    base = stereo.LandmarkSize(10.0, 1.0, axis_offset_m=0.5, axis_offset_sigma_m=0.3)
    rb1 = stereo.landmark_range(disp, box, K, 0.3, base, cfg)
    import dataclasses

    rb2 = stereo.landmark_range(disp, box, K, 0.3, dataclasses.replace(base, range_sigma_factor=2.5), cfg)
    assert isinstance(rb1, stereo.RangeBearing) and isinstance(rb2, stereo.RangeBearing)
    surface = rb1.surface_range_m
    stereo_part = surface * surface * cfg.disparity_sigma_px / (400.0 * 0.3)
    assert rb1.sigma_m == pytest.approx(math.hypot(stereo_part, 0.3), rel=1e-9)
    assert rb2.sigma_m == pytest.approx(math.hypot(2.5 * stereo_part, 0.3), rel=1e-9)
    assert rb2.range_m == rb1.range_m and rb2.bearing_rad == rb1.bearing_rad  # only the sigma changes
