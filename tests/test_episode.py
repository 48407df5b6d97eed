"""Scene tests: the closed loop on the default battlefield, both perception modes, both approaches."""

from __future__ import annotations

import csv
import json
import subprocess
import sys

import numpy as np
import pytest

from secnav.description.resources import PROJECT_ROOT as ROOT
from secnav.description.scenario import load_scenario
from secnav.episode import EpisodeConfig, EpisodeSummary, run_episode, write_outputs
from secnav.guidance.safe_path import build_safe_path

SCENARIO = load_scenario(ROOT / "sim/scenes/battlefield.yaml")
SHORT = "pc1-p1"  # 46 m, the shortest path


def assert_safe_arrival(summary: EpisodeSummary) -> None:
    m = summary.metrics
    assert summary.status == "goal", summary
    assert m.reached_goal
    assert m.inside_fraction == 1.0
    assert m.hazard_intrusions == 0
    assert m.min_margin_m > 0


@pytest.fixture(scope="module")
def model_run():
    return run_episode(SCENARIO, EpisodeConfig(path_id=SHORT, perception="model", seed=1))


def test_model_perception_episode_reaches_the_goal_inside_the_corridor(model_run):
    s = model_run.summary
    assert_safe_arrival(s)
    assert s.metrics.fde_m < 1.0 and s.metrics.ade_m < 1.0
    assert s.metrics.ape_rmse_m < 0.5
    assert s.fixes > 0.6 * s.captures  # the first metres of pc1-p1 see only 2 landmarks


def test_rendered_perception_episode_small_images():
    res = run_episode(SCENARIO, EpisodeConfig(path_id=SHORT, perception="rendered", resolution=(320, 240)))
    s = res.summary
    assert_safe_arrival(s)
    assert s.fixes > 0.5 * s.captures, s
    assert s.metrics.ape_rmse_m < 1.0


@pytest.mark.slow
@pytest.mark.parametrize("path_id", ["pc2-p1", "pc3-p1"])
def test_rendered_perception_other_paths(path_id):
    res = run_episode(SCENARIO, EpisodeConfig(path_id=path_id, perception="rendered", resolution=(320, 240)))
    assert_safe_arrival(res.summary)


def test_ekf_beats_latest_fix_on_ade():
    ade = {"ekf": [], "lanbloc": []}
    for seed in range(3):
        for approach in ade:
            cfg = EpisodeConfig(path_id=SHORT, perception="model", approach=approach, seed=seed)
            m = run_episode(SCENARIO, cfg).summary.metrics
            assert m.inside_fraction == 1.0
            ade[approach].append(m.ade_m)
    assert np.mean(ade["ekf"]) < np.mean(ade["lanbloc"]), ade


def test_ekf_landmarks_model_perception_reaches_the_goal():
    s = run_episode(SCENARIO, EpisodeConfig(path_id=SHORT, perception="model", approach="ekf-landmarks")).summary
    assert_safe_arrival(s)
    assert s.approach == "ekf-landmarks" and s.metrics.ape_rmse_m < 0.5
    assert s.config["navigator"]["estimator"]["landmark_bearing_sigma_rad"] > 0  # its settings are recorded


def test_ekf_landmarks_rendered_short_stays_inside():
    cfg = EpisodeConfig(
        path_id=SHORT, perception="rendered", approach="ekf-landmarks", resolution=(320, 240), time_limit_s=6.0
    )
    res = run_episode(SCENARIO, cfg)
    assert res.inside.all() and res.summary.fixes > 0
    assert res.summary.metrics.ape_max_m < 1.0


def test_paper_approaches_summaries_leave_out_the_landmark_settings(model_run):
    assert "landmark_bearing_sigma_rad" not in model_run.summary.config["navigator"]["estimator"]


def _stable(summary: EpisodeSummary) -> dict:
    d = summary.to_dict()
    return {k: v for k, v in d.items() if k not in ("wall_time_s", "real_time_factor", "timings_s")}


def test_same_seed_same_summary(model_run, tmp_path):
    again = run_episode(SCENARIO, EpisodeConfig(path_id=SHORT, perception="model", seed=1))
    assert _stable(again.summary) == _stable(model_run.summary)
    assert np.array_equal(again.truth, model_run.truth)
    other = run_episode(SCENARIO, EpisodeConfig(path_id=SHORT, perception="model", seed=2))
    assert not np.array_equal(other.truth, model_run.truth)


def test_outputs_follow_the_contract(model_run, tmp_path):
    out = write_outputs(model_run, tmp_path / "run")
    summary = json.loads((out / "summary.json").read_text())
    assert summary == model_run.summary.to_dict()
    assert summary["sim_time_s"] == pytest.approx(model_run.t[-1])
    with open(out / "trajectory.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == summary["ticks"] == len(model_run.t)
    col = {k: np.array([float(r[k]) if r[k] else np.nan for r in rows]) for k in rows[0]}
    np.testing.assert_allclose(
        np.column_stack([col["x_true"], col["y_true"], col["theta_true"]]), model_run.truth, atol=1e-6
    )
    np.testing.assert_allclose(np.column_stack([col["x_est"], col["y_est"]]), model_run.estimate[:, :2], atol=1e-6)
    np.testing.assert_allclose(np.column_stack([col["x_fix"], col["y_fix"]]), model_run.fix, atol=1e-6)
    assert np.count_nonzero(~np.isnan(col["x_fix"])) == summary["fixes"]
    assert col["inside"].mean() == pytest.approx(summary["inside_fraction"])
    tum = np.loadtxt(out / "truth.tum")
    assert tum.shape == (summary["ticks"], 8)
    # TUM quaternions are unit and encode the heading about z.
    assert np.allclose(np.linalg.norm(tum[:, 4:], axis=1), 1.0)
    assert np.allclose(2 * np.arctan2(tum[:, 6], tum[:, 7]), model_run.truth[:, 2], atol=1e-6)
    est = np.loadtxt(out / "estimate.tum")
    assert np.allclose(est[:, 1:3], model_run.estimate[:, :2], atol=1e-5)
    # evo reads the files and its APE (translation, unaligned) is ours.
    from evo.core import metrics as evo_metrics
    from evo.tools import file_interface

    ref = file_interface.read_tum_trajectory_file(str(out / "truth.tum"))
    got = file_interface.read_tum_trajectory_file(str(out / "estimate.tum"))
    ape = evo_metrics.APE(evo_metrics.PoseRelation.translation_part)
    ape.process_data((ref, got))
    assert ape.get_statistic(evo_metrics.StatisticsType.rmse) == pytest.approx(summary["ape_rmse_m"], abs=1e-5)


def test_no_fixes_means_a_safe_stop(tmp_path):
    from dataclasses import replace

    from secnav.perception.sensor_model import load_sensor_model

    params = load_sensor_model()
    blind = replace(params, p_detect=tuple(0.0 for _ in params.p_detect))
    path = tmp_path / "blind.json"
    blind.to_json(path)
    from secnav.navigator import NavigatorConfig

    cfg = EpisodeConfig(
        path_id=SHORT, perception="model", sensor_model=str(path), navigator=NavigatorConfig(max_fix_age_s=5.0)
    )
    s = run_episode(SCENARIO, cfg).summary
    assert s.status == "no_fix" and s.fixes == 0
    assert s.metrics.inside_fraction == 1.0
    assert s.sim_time_s < 15.0  # stopped within a few seconds of the 5 s fix age


def test_cli_run_model_perception(tmp_path):
    out = tmp_path / "cli"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "secnav",
            "run",
            "--perception",
            "model",
            "--path",
            SHORT,
            "--out",
            str(out),
            "--quiet",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert "reached_goal True" in proc.stdout
    assert json.loads((out / "summary.json").read_text())["path"] == SHORT


def test_cli_run_rejects_an_unknown_path(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "secnav", "run", "--path", "nope", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2
    assert "nope" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1


def test_the_fix_method_reaches_every_fix_of_the_episode(model_run):
    from secnav.defences import DefenceConfig
    from secnav.episode import _perception
    from secnav.navigator import Navigator, NavigatorConfig
    from secnav.world.build import build_world

    world = build_world(SCENARIO)
    for defences in (DefenceConfig(), DefenceConfig.parse("raim")):
        nav = NavigatorConfig(fix_method="resection", defences=defences)
        for perception in ("model", "rendered"):
            cfg = EpisodeConfig(path_id=SHORT, perception=perception, navigator=nav)
            localizer, sensor = _perception(SCENARIO, cfg, world, np.random.default_rng(0), None)
            used = localizer.config if localizer is not None else sensor.sensor_model.config
            assert used.fix_method == "resection" and (used.raim_alpha is not None) == defences.raim
            geometry = build_safe_path(SCENARIO.path(SHORT))
            navigator = Navigator(SCENARIO, geometry, SCENARIO.path(SHORT).start_pose, localizer, nav)
            assert navigator._identifier.config.fix_method == "resection"  # the re-fix without excluded landmarks
    nav = NavigatorConfig(fix_method="resection")
    res = run_episode(SCENARIO, EpisodeConfig(path_id=SHORT, perception="model", seed=1, navigator=nav)).summary
    assert_safe_arrival(res)
    assert res.config["navigator"]["fix_method"] == "resection"
    assert "fix_method" not in model_run.summary.config["navigator"]  # the paper's fix: summaries as before
    assert res.metrics.ape_rmse_m != model_run.summary.metrics.ape_rmse_m  # same seed, other fixes
    with pytest.raises(ValueError, match="fix_method"):
        NavigatorConfig(fix_method="triangulation")
