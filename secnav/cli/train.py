"""``secnav train-detector``: train the YOLO landmark detector offline and export it to ONNX."""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

from secnav.description.resources import BUILD_DIR, DETECTOR_WEIGHTS, regenerate_target


def _cmd_train(args: argparse.Namespace) -> int:
    from secnav.detector_training import TrainingConfig, train_detector

    config = TrainingConfig(
        data=Path(args.data),
        model=args.model,
        epochs=args.epochs,
        hours=args.hours,
        imgsz=args.imgsz,
        batch=args.batch,
        seed=args.seed,
        out=Path(args.out),
        name=args.name,
        verbose=not args.quiet,
    )
    command = "secnav train-detector " + shlex.join(sys.argv[2:] if sys.argv[1:2] == ["train-detector"] else [])
    info = train_detector(config, command)
    test, onnx_test = info["metrics"]["test"], info["metrics"]["test_onnx"]
    out = config.out
    print(
        f"detector: {out} ({out.stat().st_size / 1e6:.1f} MB), test mAP50 {test['map50']:.3f}, "
        f"mAP50-95 {test['map50_95']:.3f} (ONNX {onnx_test['map50']:.3f} / {onnx_test['map50_95']:.3f}), "
        f"trained {info['training']['wall_time_s'] / 60:.1f} min"
    )
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train-detector", help="train the YOLO landmark detector offline and export it to ONNX")
    p.add_argument("--data", default="datasets/landmarks-v1", help="dataset folder from `secnav dataset`")
    p.add_argument(
        "--model",
        default="yolov8n.yaml",
        help="ultralytics architecture yaml (default yolov8n.yaml), or a .pt checkpoint to fine-tune",
    )
    p.add_argument("--epochs", type=int, default=300, help="epoch cap (the --hours budget usually ends first)")
    p.add_argument("--hours", type=float, default=0.8, help="training time budget in hours (default 0.8)")
    p.add_argument("--imgsz", type=int, default=320, help="training and inference image size (default 320)")
    p.add_argument("--batch", type=int, default=16)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--out",
        default=str(regenerate_target(DETECTOR_WEIGHTS)),
        help="ONNX file to write, a .json beside it (default %(default)s)",
    )
    p.add_argument("--name", default="landmarks", help=f"run name under {BUILD_DIR / 'detector-runs'}")
    p.add_argument("--quiet", action="store_true", help="no per-epoch progress from ultralytics")
    p.set_defaults(func=_cmd_train)
