"""Per-stage latency of one LanBLoc fix on rendered pairs (target: <= 60 ms for the whole fix at 640x480).

    .venv/bin/python benchmarks/lanbloc.py [--views 60] [--resolution 640x480] [--threads 2]

Views are the eval-perception survey's poses (along the safe paths, see secnav/perception_eval.py). Stages:
``render_pair`` (MuJoCo, both cameras), ``detect`` (YOLO on onnxruntime, letterbox and NMS included),
``disparity`` (SGBM + sub-pixel refinement over the boxes), ``ranges`` (per-box range and bearing),
``trilateration`` (identity search, weighted LS + L-BFGS-B). ``fix`` is detect..trilateration, what the rover
pays per capture; ``fix+render`` adds the simulator's share. Figures vary with the load on the machine: run it
on an idle one.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

from secnav.cli.common import parse_resolution
from secnav.description.resources import DEFAULT_SCENARIO
from secnav.description.scenario import load_scenario
from secnav.perception.detector import OnnxDetector
from secnav.perception.stereo import set_opencv_threads
from secnav.perception_eval import survey

STAGES = ("render_pair", "detect", "disparity", "ranges", "trilateration")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--views", type=int, default=60)
    p.add_argument("--resolution", type=parse_resolution, default=(640, 480))
    p.add_argument("--threads", type=int, default=2, help="onnxruntime and OpenCV threads")
    p.add_argument("--seed", type=int, default=1)
    args = p.parse_args(argv)
    set_opencv_threads(args.threads)
    scenario = load_scenario(DEFAULT_SCENARIO)
    scenario = dataclasses.replace(scenario, camera=dataclasses.replace(scenario.camera, resolution=args.resolution))
    detector = OnnxDetector(threads=args.threads)
    detector(np.zeros((args.resolution[1], args.resolution[0], 3), np.uint8))  # warm-up
    _, outcomes = survey(scenario, args.views, args.seed, detector, progress=False)
    rows = {k: np.array([1e3 * o.timings.get(k, 0.0) for o in outcomes]) for k in STAGES}
    rows["fix"] = sum(rows[k] for k in STAGES[1:])
    rows["fix+render"] = rows["fix"] + rows["render_pair"]
    w, h = args.resolution
    fixes = sum(o.fix_xy is not None for o in outcomes)
    print(f"LanBLoc latency at {w}x{h}, {args.views} views ({fixes} fixes), {args.threads} threads, ms")
    print(f"{'stage':<14}{'median':>9}{'mean':>9}{'p90':>9}{'max':>9}")
    for k, v in rows.items():
        print(f"{k:<14}{np.median(v):9.1f}{v.mean():9.1f}{np.percentile(v, 90):9.1f}{v.max():9.1f}")
    target = 60.0
    med = float(np.median(rows["fix"]))
    print(
        f"whole fix (detect..trilateration): median {med:.1f} ms, target <= {target:.0f} ms: "
        f"{'met' if med <= target else 'missed'}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
