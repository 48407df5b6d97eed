"""``secnav train-detector``: train the YOLO landmark detector offline and export it to ONNX."""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path

from secnav.cli.common import SEED, dataset_dir, input_file, integer, number, output_file
from secnav.description.messages import shown
from secnav.description.resources import BUILD_DIR, DETECTOR_WEIGHTS, regenerate_target


def image_size(text: str) -> int:
    """ultralytics' image size: a multiple of 32 in [32, 1280] (= TrainingConfig's check)."""
    v = integer(32, 1280)(text)
    if v % 32:
        raise argparse.ArgumentTypeError(f"{shown(text)} is not a multiple of 32 in [32, 1280]")
    return v


def model_spec(text: str) -> str:
    """An ultralytics architecture ``.yaml`` (a name it knows or a file) or a ``.pt`` checkpoint file."""
    if text.endswith(".pt"):
        return input_file(text)
    if not text.endswith((".yaml", ".yml")) or not text.isprintable():
        raise argparse.ArgumentTypeError(f"expected an architecture .yaml or a .pt checkpoint, got {shown(text)}")
    return text


def run_name(text: str) -> str:
    """A run folder's name: one path component."""
    if not text or not text.isprintable() or "/" in text or "\\" in text or text in (".", ".."):
        raise argparse.ArgumentTypeError(f"expected a plain folder name, got {shown(text)}")
    return text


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
    p.add_argument(
        "--data", type=dataset_dir, default="datasets/landmarks-v1", help="dataset folder from `secnav dataset`"
    )
    p.add_argument(
        "--model",
        type=model_spec,
        default="yolov8n.yaml",
        help="ultralytics architecture yaml (default yolov8n.yaml), or a .pt checkpoint to fine-tune",
    )
    p.add_argument(
        "--epochs", type=integer(1, 100_000), default=300, help="epoch cap (the --hours budget usually ends first)"
    )
    p.add_argument(
        "--hours", type=number(0.01, 48, unit="h"), default=0.8, help="training time budget in hours (default 0.8)"
    )
    p.add_argument("--imgsz", type=image_size, default=320, help="training and inference image size (default 320)")
    p.add_argument("--batch", type=integer(1, 4096), default=16)
    p.add_argument("--seed", type=SEED, default=0)
    p.add_argument(
        "--out",
        type=output_file,
        default=str(regenerate_target(DETECTOR_WEIGHTS)),
        help="ONNX file to write, a .json beside it (default %(default)s)",
    )
    p.add_argument("--name", type=run_name, default="landmarks", help=f"run name under {BUILD_DIR / 'detector-runs'}")
    p.add_argument("--quiet", action="store_true", help="no per-epoch progress from ultralytics")
    p.set_defaults(func=_cmd_train)
