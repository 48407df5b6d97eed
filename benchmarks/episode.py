"""Real-time factor of closed-loop episodes, split per stage, with and without a Rerun recording.

    .venv/bin/python benchmarks/episode.py [--path pc1-p1] [--sim-seconds 40] [--resolution 640x480]

Runs, on the default battlefield:

1. a rendered-perception episode (the real pipeline: MuJoCo stereo pair at 5 Hz, YOLO, SGBM, trilateration),
   capped at ``--sim-seconds`` of simulated time (target: >= 2x real time at 640x480);
2. the same episode recorded to an .rrd (recording overhead, target < 20 % of the wall time, and file size
   per simulated minute, target < 50 MB at 640x480 and 5 Hz);
3. a model-perception episode over the whole path (target >= 300x real time).

Stages (seconds of wall time): physics (mj_step and the env), render, detect, disparity, ranges,
trilateration, sensor_model, estimate (EKF), guidance, recording; ``other`` is the loop's own overhead.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from secnav.cli.common import parse_resolution
from secnav.description.resources import DEFAULT_SCENARIO
from secnav.description.scenario import load_scenario
from secnav.episode import EpisodeConfig, EpisodeSummary, configure_scenario, rig_calibration, run_episode
from secnav.guidance.safe_path import build_safe_path
from secnav.perception.detector import OnnxDetector

STAGES = (
    "physics",
    "render",
    "detect",
    "disparity",
    "ranges",
    "trilateration",
    "sensor_model",
    "estimate",
    "guidance",
    "recording",
)


def loop_wall_s(summary: EpisodeSummary) -> float:
    """Wall seconds of the closed loop itself: the episode's wall time without the set-up."""
    return summary.wall_time_s - summary.timings_s.get("setup", 0.0)


def report(name: str, summary: EpisodeSummary) -> None:
    t = summary.timings_s
    wall = loop_wall_s(summary)
    known = sum(t.get(k, 0.0) for k in STAGES)
    print(
        f"\n{name}: {summary.status}, {summary.sim_time_s:.1f} s simulated in {wall:.2f} s "
        f"(+{t.get('setup', 0):.1f} s set-up): {summary.sim_time_s / wall:.1f}x real time; "
        f"fixes {summary.fixes}/{summary.captures}, APE rmse {summary.metrics.ape_rmse_m:.3f} m"
    )
    for k in (*STAGES, "other"):
        v = t.get(k, 0.0) if k != "other" else max(wall - known, 0.0)
        if v > 0:
            print(f"  {k:<14}{v:8.2f} s {100 * v / wall:6.1f} %")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--path", default="pc1-p1")
    p.add_argument("--sim-seconds", type=float, default=40.0)
    p.add_argument("--resolution", type=parse_resolution, default=(640, 480))
    p.add_argument("--model-path", default=None, help="path for the model-perception run (default: --path)")
    args = p.parse_args(argv)
    scenario = load_scenario(DEFAULT_SCENARIO)
    detector = OnnxDetector()
    rendered = EpisodeConfig(path_id=args.path, resolution=args.resolution, time_limit_s=args.sim_seconds)
    res = run_episode(scenario, rendered, detector=detector)
    report(f"rendered {args.resolution[0]}x{args.resolution[1]}, {args.path}", res.summary)
    plain_wall = loop_wall_s(res.summary)

    from secnav.recording import Recorder

    with tempfile.TemporaryDirectory() as tmp:
        rrd = Path(tmp) / "episode.rrd"
        configured = configure_scenario(scenario, rendered)
        recorder = Recorder(
            configured,
            build_safe_path(configured.path(args.path)),
            rig_calibration(configured),
            record_path=rrd,
        )
        rec = run_episode(scenario, rendered, detector=detector, recorder=recorder)
        report("same, recorded", rec.summary)
        rec_wall = loop_wall_s(rec.summary)
        size_mb = rrd.stat().st_size / 1e6
        minutes = rec.summary.sim_time_s / 60.0
        print(
            f"  recording: {rec.summary.timings_s['recording']:.2f} s logging, wall {rec_wall:.2f} s vs "
            f"{plain_wall:.2f} s unrecorded ({100 * (rec_wall / plain_wall - 1):+.1f} %); file {size_mb:.1f} MB "
            f"= {size_mb / minutes:.1f} MB per simulated minute"
        )

    model = EpisodeConfig(path_id=args.model_path or args.path, perception="model")
    res = run_episode(scenario, model)
    report(f"model perception, {model.path_id} (whole path)", res.summary)
    return 0


if __name__ == "__main__":
    sys.exit(main())
