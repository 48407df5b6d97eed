"""Ultralytics without a network: the environment it needs, set before it is imported.

Ultralytics probes the network at import (``ONLINE = is_online()``), fetches ``Arial.ttf`` from
GitHub when a dataset is checked, and writes a settings file under ``~/.config``. Nothing may be
downloaded here, so every entry point that imports ultralytics first calls :func:`configure`:

- ``YOLO_OFFLINE=1`` turns the online checks off;
- ``YOLO_CONFIG_DIR`` points into :data:`~secnav.description.resources.BUILD_DIR` (the checkout's ``build/``,
  a per-user cache when installed), so settings stay out of ``~/.config`` and out of site-packages;
- matplotlib's DejaVuSans (a dependency, so always on disk) is copied there as ``Arial.ttf``;
- ``YOLO_VERBOSE=False`` unless the caller asks for ultralytics' own log.
"""

from __future__ import annotations

import os
import shutil
import sys
from pathlib import Path

from secnav.description.resources import BUILD_DIR

# Re-exported for secnav.detector_training, which builds its paths on it.

DEFAULT_CONFIG_DIR = BUILD_DIR / "ultralytics"


def configure(config_dir: Path | None = None, *, verbose: bool = False) -> Path:
    """Set the offline environment for ultralytics and return its config folder.

    Must run before the first ``import ultralytics`` in the process; raises ``RuntimeError``
    otherwise, because ultralytics reads these variables once, at import.
    """
    config_dir = Path(config_dir or DEFAULT_CONFIG_DIR)
    if "ultralytics" in sys.modules and os.environ.get("YOLO_OFFLINE") != "1":
        raise RuntimeError(
            "ultralytics was imported before secnav.perception.offline.configure(); "
            "it would already have probed the network"
        )
    font_dir = config_dir / "Ultralytics"
    font_dir.mkdir(parents=True, exist_ok=True)
    font = font_dir / "Arial.ttf"
    if not font.exists():
        import matplotlib

        source = Path(matplotlib.get_data_path()) / "fonts" / "ttf" / "DejaVuSans.ttf"
        tmp = font.with_suffix(".tmp")
        shutil.copyfile(source, tmp)
        os.replace(tmp, font)
    os.environ["YOLO_OFFLINE"] = "1"
    os.environ["YOLO_CONFIG_DIR"] = str(config_dir)
    os.environ.setdefault("YOLO_VERBOSE", "True" if verbose else "False")
    return config_dir
