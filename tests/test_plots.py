"""secnav.plots: the trajectory map of `secnav run` and the fix-error plot, checked by their pixels."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
from conftest import BATTLEFIELD

from secnav.description.scenario import load_scenario
from secnav.guidance.safe_path import build_safe_path
from secnav.plots import ESTIMATE, TRUTH, plot_fix_error_along_paths, plot_trajectory


def _rgb(hex_colour: str) -> np.ndarray:
    return np.array([int(hex_colour[i : i + 2], 16) for i in (1, 3, 5)], dtype=float)


def _share(image: np.ndarray, colour: str, tol: float = 30.0) -> float:
    return float((np.abs(image[..., :3].astype(float) - _rgb(colour)).max(axis=2) < tol).mean())


def _png(path):
    from PIL import Image

    return np.asarray(Image.open(path).convert("RGB"))


def test_trajectory_plot_draws_the_tracks_where_they_are(tmp_path):
    """A truth track along the reference and an estimate shifted 3 m east: both colours appear, and the estimate's
    pixels lie to the right of the truth's (the map is north up, east right)."""
    scenario = load_scenario(BATTLEFIELD)
    geometry = build_safe_path(scenario.safe_paths[0])
    s = np.linspace(0.0, geometry.length_m, 200)
    truth = np.array([geometry.point_at(v) for v in s])
    estimate = truth + np.array([3.0, 0.0])
    fixes = np.full_like(truth, np.nan)
    fixes[::10] = truth[::10] + 0.2
    out = plot_trajectory(scenario, geometry, truth, estimate, fixes, tmp_path / "t.png")
    img = _png(out)
    assert img.shape[0] > 500 and img.shape[1] > 300
    cols = {}
    for name, colour in (("truth", TRUTH), ("estimate", ESTIMATE)):
        mask = np.abs(img.astype(float) - _rgb(colour)).max(axis=2) < 30
        assert mask.mean() > 3e-4, f"no {name} pixels"
        cols[name] = np.nonzero(mask)[1].mean()
    assert cols["estimate"] > cols["truth"]


def test_fix_error_plot(tmp_path):
    scenario = load_scenario(BATTLEFIELD)
    geometry = build_safe_path(scenario.safe_paths[0])
    poses = [(*geometry.point_at(v), 0.0) for v in np.linspace(0, geometry.length_m, 20)]
    fixes = [None if k % 4 == 0 else (p[0] + 0.3, p[1]) for k, p in enumerate(poses)]
    out = plot_fix_error_along_paths(scenario, poses, fixes, tmp_path / "f.png")
    assert _png(out).shape[0] > 300


def test_run_writes_trajectory_png(tmp_path):
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "secnav", "run", "--path", "pc1-p1", "--perception", "model", "--time-limit", "5"]
    proc = subprocess.run([*cmd, "--out", str(out), "--quiet"], capture_output=True, text=True, timeout=300)
    assert proc.returncode in (0, 1), proc.stderr  # 1: the time limit ends it before the goal
    assert {"summary.json", "trajectory.csv", "trajectory.png"} <= {p.name for p in out.iterdir()}
    assert _share(_png(out / "trajectory.png"), TRUTH) > 1e-4


def test_error_along_paths_plot_puts_the_larger_error_higher(tmp_path):
    """Per class panel, the approach with the larger mean error is drawn above the other (y grows upwards)."""
    from secnav.plots import APPROACH_COLOURS, plot_error_along_paths

    x = np.linspace(0.01, 0.99, 50)
    curves = {(c, "lanbloc"): (x, np.full(50, 1.0)) for c in (1, 2)}
    curves |= {(c, "ekf"): (x, np.full(50, 0.2)) for c in (1, 2)}
    out = plot_error_along_paths(curves, tmp_path / "e.png", title="t")
    assert out == tmp_path / "e.png" and out.is_file()
    img = _png(out)
    rows = {}
    for ap in ("lanbloc", "ekf"):
        mask = np.abs(img.astype(float) - _rgb(APPROACH_COLOURS[ap])).max(axis=2) < 30
        assert mask.mean() > 1e-4, f"no {ap} pixels"
        rows[ap] = np.nonzero(mask)[0].mean()
    assert rows["lanbloc"] < rows["ekf"]
