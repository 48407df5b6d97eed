"""eval-perception and calibrate-sensor on a handful of rendered views."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest
from conftest import BATTLEFIELD

from secnav.description.scenario import load_scenario
from secnav.perception.identification import FIX_METHODS
from secnav.perception.sensor_model import load_sensor_model
from secnav.perception_eval import ViewOutcome, localization_figures, sample_poses, summarize, survey, survey_by_method

SCENARIO = load_scenario(BATTLEFIELD)


def test_poses_lie_on_the_safe_paths():
    import numpy as np

    from secnav.guidance.safe_path import build_safe_path

    poses = sample_poses(SCENARIO, 50, np.random.default_rng(0))
    geos = [build_safe_path(p) for p in SCENARIO.safe_paths]
    for x, y, _ in poses:
        assert max(float(g.signed_distance((x, y))) for g in geos) >= 0.5 * 4.0 - 1e-6


@pytest.fixture(scope="module")
def surveyed():
    return survey(SCENARIO, 6, seed=3, progress=False)


def test_survey_compares_with_ground_truth(surveyed):
    records, outcomes = surveyed
    assert len(outcomes) == 6 and records
    detected = [r for r in records if r["detected"]]
    assert detected, "no visible landmark was ranged in 6 views"
    for r in detected:
        assert 0 < r["range_m"] <= 60.0
        assert abs(r["range_error_m"]) < 0.1 * r["range_m"] + 0.5
        assert abs(r["bearing_error_rad"]) < math.radians(6)  # a box cut by the border: up to ~5 deg
    fixed = [o for o in outcomes if o.fix_xy is not None]
    assert fixed
    for o in fixed:
        assert math.dist(o.fix_xy, o.pose[:2]) < 2.0


def test_both_fix_methods_run_on_the_same_measurements(surveyed):
    records, by_method = survey_by_method(SCENARIO, 6, seed=3, progress=False, fix_methods=FIX_METHODS)
    assert set(by_method) == {"trilateration", "resection"}
    # The default survey is the trilateration half of it: same views, same records, same fixes.
    assert json.dumps(records) == json.dumps(surveyed[0]) and [o.fix_xy for o in by_method["trilateration"]] == [
        o.fix_xy for o in surveyed[1]
    ]
    for tri, res in zip(by_method["trilateration"], by_method["resection"], strict=True):
        assert tri.pose == res.pose
        if res.fix_xy is not None:
            assert math.dist(res.fix_xy, res.pose[:2]) < 2.0
    figs = localization_figures(by_method["resection"])
    assert 0 < figs["fix_rate"] <= 1 and figs["outlier_excluded"] >= 0 and figs["nees_xy_mean"] > 0


def test_localization_figures_against_hand_computed_nees():
    cov = ((4.0, 0.0), (0.0, 1.0))
    outcomes = [
        ViewOutcome((0.0, 0.0, 0.0), (2.0, 1.0), None, 0.0, 3, {"trilateration": 0.002}, None, cov),  # 1 + 1
        ViewOutcome((0.0, 0.0, 0.0), (0.0, 2.0), None, 0.0, 4, {"trilateration": 0.004}, "L2", cov),  # 0 + 4
        ViewOutcome((1.0, 1.0, 0.0), None, "ranges and bearings are inconsistent (chi2 99)", None, 0, {}),
    ]
    f = localization_figures(outcomes)
    assert f["nees_xy_mean"] == 3.0 and f["nees_xy_median"] == 3.0
    assert f["outlier_excluded"] == 1 and f["fix_rate"] == round(2 / 3, 4) and f["fix_latency_median_ms"] == 3.0
    assert f["no_fix_reasons"] == {"ranges and bearings are inconsistent": 1}


def test_summary_has_the_contract_keys(surveyed):
    s = summarize(*surveyed)
    for key in ("range_error", "localization_rmse_x_m", "localization_rmse_y_m", "fix_rate", "views"):
        assert key in s
    assert set(s["range_error"]) == {"0-10", "10-20", "20-40", "40-60"}
    assert s["views"] == 6 and 0 < s["fix_rate"] <= 1


def test_summary_against_hand_computed_figures():
    nan = math.nan
    records = [
        {"range_m": 5.0, "detected": True, "range_error_m": 0.1},
        {"range_m": 15.0, "detected": True, "range_error_m": -0.3},
        {"range_m": 12.0, "detected": False, "range_error_m": nan},
        {"range_m": 30.0, "detected": False, "range_error_m": nan},
    ]
    outcomes = [
        ViewOutcome((0.0, 0.0, 0.0), (3.0, 4.0), None, 0.1, 3, {"detect": 0.010, "total": 0.020}),
        ViewOutcome((1.0, 1.0, 0.0), None, "landmarks are collinear (spread 0.01)", None, 0, {"detect": 0.030}),
    ]
    s = summarize(records, outcomes)
    assert s["range_error"]["0-10"] == {
        "n": 1,
        "visible": 1,
        "detected_share": 1.0,
        "median_abs_m": 0.1,
        "p95_abs_m": 0.1,
        "median_rel_pct": 2.0,
        "p95_rel_pct": 2.0,
        "median_signed_rel_pct": 2.0,
    }
    assert s["range_error"]["10-20"]["n"] == 1 and s["range_error"]["10-20"]["detected_share"] == 0.5
    assert s["range_error"]["10-20"]["median_signed_rel_pct"] == -2.0
    assert s["range_error"]["20-40"] == {"n": 0, "visible": 1}
    assert (s["localization_rmse_x_m"], s["localization_rmse_y_m"], s["localization_median_m"]) == (3.0, 4.0, 5.0)
    assert s["heading_rmse_deg"] == round(math.degrees(0.1), 4)
    assert s["fix_rate"] == 0.5 and s["landmarks_per_fix"] == 3.0 and s["views"] == 2
    assert s["no_fix_reasons"] == {"landmarks are collinear": 1}
    assert s["latency_median_ms"] == {"detect": 20.0, "total": 20.0}
    assert s["range_sigma_by_class"] == {}  # no class or sigma in these records


def test_the_range_sigma_check_is_the_error_in_sigmas_per_class():
    nan = math.nan
    records = [
        {"range_m": 15.0, "cls": "mast", "detected": True, "range_error_m": 0.6, "reported_sigma_m": 0.2},
        {"range_m": 25.0, "cls": "mast", "detected": True, "range_error_m": -0.4, "reported_sigma_m": 0.1},
        {"range_m": 35.0, "cls": "silo", "detected": True, "range_error_m": 0.05, "reported_sigma_m": 0.1},
        {"range_m": 45.0, "cls": "silo", "detected": False, "range_error_m": nan, "reported_sigma_m": nan},
        {"range_m": 45.0, "cls": "tank", "detected": True, "range_error_m": 0.3, "reported_sigma_m": 0.0},
    ]
    got = summarize(records, [])["range_sigma_by_class"]
    # mast: z = 3 and -4, mean -0.5, RMS sqrt(12.5); silo: one z of 0.5; the tank's zero sigma says nothing
    assert got == {
        "mast": {"n": 2, "mean_z": -0.5, "rms_z": round(math.sqrt(12.5), 3)},
        "silo": {"n": 1, "mean_z": 0.5, "rms_z": 0.5},
    }


def test_cli_eval_and_calibrate(tmp_path):
    out = tmp_path / "perc"
    cmd = [sys.executable, "-m", "secnav", "eval-perception", "--views", "4", "--out", str(out), "--quiet"]
    proc = subprocess.run(
        [*cmd, "--fix-method", "both"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    data = json.loads((out / "perception.json").read_text())
    for key in ("map50", "map50_95", "range_error", "localization_rmse_x_m", "localization_rmse_y_m", "fix_rate"):
        assert key in data
    assert data["views"] == 4 and (out / "range_error.png").stat().st_size > 1000
    assert data["fix_method"] == "trilateration" and set(data["fix_methods"]) == {"trilateration", "resection"}
    assert "resection" in proc.stdout
    assert (out / "fix_error.png").stat().st_size > 1000
    model = tmp_path / "sensor.json"
    proc = subprocess.run(
        [sys.executable, "-m", "secnav", "calibrate-sensor", "--views", "8", "--out", str(model), "--quiet"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    params = load_sensor_model(model)
    assert params.fit_info["views"] == 8
    assert all(0 <= p <= 1 for p in params.p_detect)


def test_cli_rejects_zero_views(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "secnav", "eval-perception", "--views", "0", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2 and "--views" in proc.stderr
