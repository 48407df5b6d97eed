"""Scene tests: the closed loop on the default battlefield, both perception modes, both approaches."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from secnav.description.scenario import load_scenario
from secnav.episode import EpisodeConfig, run_episode, write_outputs

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = load_scenario(ROOT / "sim/scenes/battlefield.yaml")
SHORT = "pc1-p1"  # 46 m, the shortest path


def assert_safe_arrival(summary: dict) -> None:
    assert summary["status"] == "goal", summary
    assert summary["reached_goal"]
    assert summary["inside_fraction"] == 1.0
    assert summary["hazard_intrusions"] == 0
    assert summary["min_margin_m"] > 0


@pytest.fixture(scope="module")
def model_run():
    return run_episode(SCENARIO, EpisodeConfig(path_id=SHORT, perception="model", seed=1))


def test_model_perception_episode_reaches_the_goal_inside_the_corridor(model_run):
    s = model_run.summary
    assert_safe_arrival(s)
    assert s["perception"] == "model" and s["approach"] == "ekf"
    assert s["fde_m"] < 1.0 and s["ade_m"] < 1.0
    assert s["ape_rmse_m"] < 0.5
    assert s["fixes"] > 0.6 * s["captures"]  # the first metres of pc1-p1 see only 2 landmarks


def test_rendered_perception_episode_small_images():
    res = run_episode(SCENARIO, EpisodeConfig(path_id=SHORT, perception="rendered", resolution=(320, 240)))
    s = res.summary
    assert_safe_arrival(s)
    assert s["fixes"] > 0.5 * s["captures"], s
    assert s["ape_rmse_m"] < 1.0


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
            s = run_episode(SCENARIO, cfg).summary
            assert s["inside_fraction"] == 1.0
            ade[approach].append(s["ade_m"])
    assert np.mean(ade["ekf"]) < np.mean(ade["lanbloc"]), ade


def _stable(summary: dict) -> dict:
    return {k: v for k, v in summary.items() if k not in ("wall_time_s", "real_time_factor", "timings_s")}


def test_same_seed_same_summary(model_run, tmp_path):
    again = run_episode(SCENARIO, EpisodeConfig(path_id=SHORT, perception="model", seed=1))
    assert _stable(again.summary) == _stable(model_run.summary)
    assert np.array_equal(again.truth, model_run.truth)
    other = run_episode(SCENARIO, EpisodeConfig(path_id=SHORT, perception="model", seed=2))
    assert not np.array_equal(other.truth, model_run.truth)


def test_outputs_follow_the_contract(model_run, tmp_path):
    out = write_outputs(model_run, tmp_path / "run")
    summary = json.loads((out / "summary.json").read_text())
    for key in [
        "scenario",
        "path",
        "approach",
        "perception",
        "seed",
        "reached_goal",
        "inside_fraction",
        "min_margin_m",
        "hazard_intrusions",
        "ade_m",
        "fde_m",
        "length_error_pct",
        "ape_rmse_m",
        "ape_mean_m",
        "ape_max_m",
        "fixes",
        "ticks",
        "sim_time_s",
        "wall_time_s",
        "config",
    ]:
        assert key in summary, key
    lines = (out / "trajectory.csv").read_text().splitlines()
    assert lines[0] == "t,x_true,y_true,theta_true,x_est,y_est,theta_est,x_fix,y_fix,inside"
    assert len(lines) == summary["ticks"] + 1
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
    assert s["status"] == "no_fix" and s["fixes"] == 0
    assert s["inside_fraction"] == 1.0
    assert s["sim_time_s"] < 15.0


def test_navigator_reads_only_observations():
    """The navigator's inputs are the observation keys the environment declares: no ground truth leaks in."""
    from secnav.episode import rig_calibration
    from secnav.guidance.safe_path import build_safe_path
    from secnav.navigator import Navigator

    path = SCENARIO.path(SHORT)
    nav = Navigator(SCENARIO, build_safe_path(path), path.start_pose, localizer=None)

    seen: set[str] = set()

    class Watched(dict):
        def __getitem__(self, key):
            seen.add(key)
            return super().__getitem__(key)

        def __contains__(self, key):
            seen.add(key)
            return super().__contains__(key)

    obs = Watched(
        time=0.0,
        wheel_angles=np.zeros(2),
        gyro_z=0.0,
        capture=True,
        fix_ok=True,
        fix_xy=np.array(path.start_pose[:2]),
        fix_cov=np.eye(2) * 0.01,
        fix_heading=path.start_pose[2],
        fix_heading_sigma=0.01,
    )
    for _ in range(3):
        nav.act(obs)
    assert seen <= set(obs)
    assert rig_calibration(SCENARIO).baseline_m == SCENARIO.camera.baseline_m


def test_cli_run_model_perception(tmp_path):
    out = tmp_path / "cli"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "secnav.cli",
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
        [sys.executable, "-m", "secnav.cli", "run", "--path", "nope", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2
    assert "nope" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
