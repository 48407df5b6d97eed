"""The `secnav` command: render writes a textured stereo pair; bad input exits with one line."""

from __future__ import annotations

import numpy as np
from conftest import PROVING_GROUND
from PIL import Image

from secnav.cli import main


def test_render_writes_a_textured_stereo_pair(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["render", "--scenario", str(PROVING_GROUND), "--resolution", "96x72", "--out", str(out)]) == 0
    left = np.asarray(Image.open(out / "left.png"))
    right = np.asarray(Image.open(out / "right.png"))
    assert left.shape == right.shape == (72, 96, 3)
    assert not np.array_equal(left, right), "the two cameras see the scene from different places"
    ground = left[48:, :, :].astype(float)
    assert ground.std() > 5.0, "the ground must be textured, not flat colour"
    assert (out / "depth.png").exists()
    assert not list(out.glob(".*.tmp")), "no temporary files left behind"
    assert str(out / "left.png") in capsys.readouterr().out


def test_bad_arguments_exit_non_zero_with_one_line(tmp_path, capsys):
    assert main(["render", "--scenario", str(PROVING_GROUND), "--path", "nope", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no path with id 'nope'" in err[0]
    assert main(["check", str(tmp_path / "missing.yaml")]) == 1


def test_python_m_secnav_battlefield_is_the_battlefield_command():
    # `python -m secnav.battlefield` (the module the docs name) runs `secnav battlefield`, arguments and all.
    import subprocess
    import sys

    out = subprocess.run(
        [sys.executable, "-m", "secnav.battlefield", "--help"], capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("usage: secnav battlefield") and "--seed SEED" in out.stdout
    bad = subprocess.run(
        [sys.executable, "-m", "secnav.battlefield", "--seed", "x"], capture_output=True, text=True, timeout=120
    )
    assert bad.returncode == 2 and "--seed" in bad.stderr
