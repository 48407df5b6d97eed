"""secnav.snapshot: the real Rerun viewer (headless, Vulkan; lavapipe on a CPU) pictures a short rendered episode.

The picture is judged by its pixels in the regions of the default blueprint where the map, the rover's 3-D view
and the left camera sit: each must be drawn (bright, varied pixels), not the viewer's near-black empty panel.
Skips only where no Vulkan driver is installed (`make test` installs Mesa's).
"""

from __future__ import annotations

import numpy as np
import pytest
from conftest import BATTLEFIELD

from secnav.snapshot import snapshot, vulkan_missing

pytestmark = pytest.mark.skipif(vulkan_missing() is not None, reason=f"viewer cannot render: {vulkan_missing()}")

# Inner parts of the default blueprint's views, as fractions (x0, y0, x1, y1) of the screenshot: the map is the
# left column's upper 3/4, the rover view the right column's upper 3/5, the left camera the lower right quarter's
# left half. Inset, so the titles and borders of the views stay out.
REGIONS = {
    "map": (0.05, 0.12, 0.45, 0.60),
    "rover": (0.55, 0.12, 0.95, 0.52),
    "left camera": (0.52, 0.70, 0.73, 0.92),
}


def _region(image: np.ndarray, box: tuple[float, float, float, float]) -> np.ndarray:
    h, w = image.shape[:2]
    x0, y0, x1, y1 = box
    return image[int(y0 * h) : int(y1 * h), int(x0 * w) : int(x1 * w), :3].astype(float)


@pytest.fixture(scope="module")
def episode_rrd(tmp_path_factory):
    from secnav.description.scenario import load_scenario
    from secnav.episode import EpisodeConfig, configure_scenario, rig_calibration, run_episode
    from secnav.guidance.safe_path import build_safe_path
    from secnav.recording import Recorder

    rrd = tmp_path_factory.mktemp("snap") / "ep.rrd"
    cfg = EpisodeConfig(path_id="pc1-p1", resolution=(320, 240), time_limit_s=3.0)
    scenario = load_scenario(BATTLEFIELD)
    configured = configure_scenario(scenario, cfg)
    rec = Recorder(configured, build_safe_path(configured.path("pc1-p1")), rig_calibration(configured), record_path=rrd)
    summary = run_episode(scenario, cfg, recorder=rec).summary
    return rrd, summary


def test_the_viewer_draws_map_rover_view_and_left_camera(episode_rrd, tmp_path):
    from PIL import Image

    rrd, summary = episode_rrd
    info = snapshot(rrd, tmp_path / "shot.png", size=(1280, 720))
    assert info.time_s == pytest.approx(summary.sim_time_s, abs=1e-6)  # default: the end of sim_time
    assert {"Map", "Rover", "Left camera", "Depth"} <= set(info.views)
    image = np.asarray(Image.open(info.path).convert("RGB"))
    assert image.shape[1] >= 1280 and image.shape[0] >= 720
    blank = _region(image, (0.0, 0.0, 1.0, 0.03))  # the top bar: the viewer's own dark panel colour
    assert blank.max(axis=2).mean() < 60
    for name, box in REGIONS.items():
        px = _region(image, box)
        drawn = (px.max(axis=2) > 50).mean()  # the empty panel is near-black; terrain, sky and ground are not
        spread = px.std(axis=(0, 1)).max()
        assert drawn > 0.3, f"{name}: only {drawn:.0%} of its pixels are drawn"
        assert spread > 8.0, f"{name}: flat (std {spread:.1f})"


def test_a_time_outside_the_recording_is_refused(episode_rrd, tmp_path):
    rrd, summary = episode_rrd
    with pytest.raises(ValueError, match="outside the recording's sim_time range"):
        snapshot(rrd, tmp_path / "late.png", time_s=summary.sim_time_s + 100.0, size=(640, 400))
    assert list(tmp_path.iterdir()) == []  # no picture, no viewer log left behind
