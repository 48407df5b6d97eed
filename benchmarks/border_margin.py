"""How far inside the image the detector puts the edge of a box that the image border cuts.

    .venv/bin/python benchmarks/border_margin.py [--views 300] [--scenario FILE] [--seed 5]

Views are the eval-perception survey's kind of pose (along the safe paths, secnav/perception_eval.py), labelled by
MuJoCo's segmentation (the dataset labeller: each landmark's box from the pixels it covers). Each detection of the
committed weights is matched to the labelled box of its class with the largest IoU (at least 0.3). A labelled box
whose edge lies on the left or right border is *cut*. Printed: the detector's distance from the border of the cut
boxes (percentiles), and for margins of 1-8 px how many cut boxes a rule "cut when the edge is within the margin"
misses and how many boxes that are not cut it flags. `secnav.perception.stereo.BORDER_MARGIN_FRACTION` (4 px at
640) is set from this (docs/perception.md, "Boxes cut by the image border").
"""

from __future__ import annotations

import argparse
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

from secnav.cli.common import positive_int
from secnav.description.resources import DEFAULT_SCENARIO
from secnav.description.scenario import load_scenario
from secnav.perception.detector import OnnxDetector
from secnav.perception.stereo import BORDER_MARGIN_FRACTION
from secnav.perception_eval import sample_poses

MIN_IOU = 0.3


def _iou(a: tuple[float, float, float, float], b: tuple[float, float, float, float]) -> float:
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - ix * iy
    return ix * iy / union if union > 0 else 0.0


def measure(scenario_path: str, views: int, seed: int) -> tuple[np.ndarray, int]:
    """Per matched detection: (labelled left gap, labelled right gap, detected left gap, detected right gap), px;
    and the image width."""
    from secnav.datagen.labeller import Labeller
    from secnav.datagen.poses import ViewPose
    from secnav.progress import Progress
    from secnav.world.build import build_world

    scenario = load_scenario(scenario_path)
    poses = sample_poses(scenario, views, np.random.default_rng(seed))
    detector = OnnxDetector()
    rows = []
    with Labeller(build_world(scenario)) as labeller, Progress(views, "views") as bar:
        width = labeller.width
        for pose in poses:
            view = labeller.render_view(ViewPose(*pose))
            detections = detector(view.image)
            for box in view.boxes + view.skipped:
                if box.visible_px == 0:
                    continue
                truth = (float(box.x_min), float(box.y_min), float(box.x_max), float(box.y_max))
                same = [d for d in detections if d.cls == box.cls]
                if not same:
                    continue
                best = max(same, key=lambda d: _iou(d.box, truth))
                if _iou(best.box, truth) >= MIN_IOU:
                    rows.append((truth[0], width - truth[2], best.box[0], width - best.box[2]))
            bar.update()
    return np.array(rows, dtype=float).reshape(-1, 4), width


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenario", default=str(DEFAULT_SCENARIO))
    parser.add_argument("--views", type=positive_int, default=300)
    parser.add_argument("--seed", type=int, default=5)
    args = parser.parse_args()
    a, width = measure(args.scenario, args.views, args.seed)
    cut_l, cut_r = a[:, 0] <= 0.0, a[:, 1] <= 0.0
    print(f"{len(a)} matched detections at {width} px wide; cut by the border: {cut_l.sum()} left, {cut_r.sum()} right")
    for name, gaps in (("left", a[cut_l, 2]), ("right", a[cut_r, 3])):
        if len(gaps):
            q = np.percentile(gaps, [50, 90, 99, 100])
            print(
                f"  detected edge of the {name}-cut boxes, px inside: median {q[0]:.2f}, p90 {q[1]:.2f}, "
                f"p99 {q[2]:.2f}, max {q[3]:.2f}"
            )
    print("| margin px | cut boxes missed (left, right) | boxes not cut but flagged (left, right) |")
    print("|---|---|---|")
    for m in (1, 2, 3, 4, 6, 8):
        missed = (int((a[cut_l, 2] > m).sum()), int((a[cut_r, 3] > m).sum()))
        flagged = (int((a[~cut_l, 2] <= m).sum()), int((a[~cut_r, 3] <= m).sum()))
        print(f"| {m} | {missed[0]} / {cut_l.sum()}, {missed[1]} / {cut_r.sum()} | {flagged[0]}, {flagged[1]} |")
    print(f"secnav's margin at this width: {BORDER_MARGIN_FRACTION * width:.2f} px")


if __name__ == "__main__":
    main()
