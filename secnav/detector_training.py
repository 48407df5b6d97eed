"""Train the landmark detector on a ``secnav dataset`` folder and export it to ONNX.

``secnav train-detector --data datasets/landmarks-v1 --out sim/assets/detector/landmarks.onnx``

An ultralytics YOLO model is built from its architecture yaml (``yolov8n.yaml``: no pretrained
weights can be downloaded here), trained on CPU fully offline (see :mod:`secnav.perception.offline`),
evaluated on the dataset's held-out ``test`` split, exported to ONNX and written next to a JSON file
(classes, image size, the training command, metrics, dataset seed). The runtime detector
(:mod:`secnav.perception.detector`) reads both; it needs onnxruntime only.

Needs the ``train`` extra: ``pip install -e .[train]``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shlex
import shutil
import sys
import time
from pathlib import Path
from typing import Any

from secnav.files import atomic_write_text
from secnav.perception import offline

DEFAULT_OUT = offline.PROJECT_ROOT / "sim" / "assets" / "detector" / "landmarks.onnx"
RUNS_DIR = offline.PROJECT_ROOT / "build" / "detector-runs"


def add_arguments(p: argparse.ArgumentParser) -> None:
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
    p.add_argument("--out", default=str(DEFAULT_OUT), help="ONNX file to write (a .json is written beside it)")
    p.add_argument("--name", default="landmarks", help="run name under build/detector-runs/")
    p.add_argument("--quiet", action="store_true", help="no per-epoch progress from ultralytics")


def _check_args(args: argparse.Namespace) -> Path:
    data = Path(args.data)
    yaml_path = data / "data.yaml"
    if not yaml_path.is_file():
        raise ValueError(f"{yaml_path}: not found; make a dataset first with `secnav dataset --out {data}`")
    if not 32 <= args.imgsz <= 1280 or args.imgsz % 32:
        raise ValueError(f"--imgsz: {args.imgsz} must be a multiple of 32 in [32, 1280]")
    if not 0.01 <= args.hours <= 48:
        raise ValueError(f"--hours: {args.hours} is outside [0.01, 48]")
    if args.epochs < 1 or args.batch < 1:
        raise ValueError("--epochs and --batch must be >= 1")
    return yaml_path


def _metrics(result: Any) -> dict[str, float]:
    return {"map50": round(float(result.box.map50), 4), "map50_95": round(float(result.box.map), 4)}


def run(args: argparse.Namespace) -> int:
    data_yaml = _check_args(args)
    offline.configure(verbose=not args.quiet)
    import torch
    import ultralytics
    import ultralytics.utils.torch_utils as ul_torch_utils
    from ultralytics import YOLO

    # Ultralytics sets torch's threads to cpu_count - 1 when it selects the CPU: a single thread on 2 cores,
    # about half the speed. All cores train here (workers=0: no dataloader processes compete).
    ul_torch_utils.NUM_THREADS = os.cpu_count() or 1
    out = Path(args.out)
    manifest = json.loads((data_yaml.parent / "manifest.json").read_text())
    started = time.perf_counter()
    model = YOLO(args.model)
    model.train(
        data=str(data_yaml.resolve()),
        epochs=args.epochs,
        time=args.hours,
        imgsz=args.imgsz,
        batch=args.batch,
        nbs=args.batch,
        cache="ram",
        workers=0,
        amp=False,
        plots=False,
        device="cpu",
        seed=args.seed,
        deterministic=True,
        project=str(RUNS_DIR),
        name=args.name,
        exist_ok=True,
        verbose=not args.quiet,
    )
    train_s = time.perf_counter() - started
    best = RUNS_DIR / args.name / "weights" / "best.pt"
    trained = YOLO(str(best))
    common = dict(data=str(data_yaml.resolve()), imgsz=args.imgsz, batch=args.batch, plots=False, device="cpu")
    val_metrics = _metrics(trained.val(split="val", **common))
    test_metrics = _metrics(trained.val(split="test", **common))
    exported = Path(trained.export(format="onnx", imgsz=args.imgsz, simplify=True, dynamic=False, device="cpu"))
    onnx_test = _metrics(YOLO(str(exported), task="detect").val(split="test", **common))
    results_csv = RUNS_DIR / args.name / "results.csv"
    epochs_done = max(0, len(results_csv.read_text().splitlines()) - 1) if results_csv.is_file() else None

    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".onnx.tmp")
    shutil.copyfile(exported, tmp)
    os.replace(tmp, out)
    names = trained.names
    info = {
        "format": "ultralytics-yolo-onnx",
        "classes": [names[i] for i in sorted(names)],
        "imgsz": args.imgsz,
        "architecture": str(trained.model.yaml.get("yaml_file", args.model)),
        "initial_weights": args.model if args.model.endswith(".pt") else None,
        "command": "secnav train-detector " + shlex.join(sys.argv[2:] if sys.argv[1:2] == ["train-detector"] else []),
        "dataset": {
            "path": str(data_yaml.parent),
            "seed": manifest.get("seed"),
            "resolution": manifest.get("resolution"),
            "images": manifest.get("images"),
            "boxes": manifest.get("boxes"),
            "label_range_m": manifest.get("thresholds", {}).get("max_range_m"),
            "scenario": manifest.get("scenario"),
        },
        "training": {
            "hours_budget": args.hours,
            "epochs_cap": args.epochs,
            "epochs_done": epochs_done,
            "batch": args.batch,
            "seed": args.seed,
            "wall_time_s": round(train_s, 1),
            "cpu_threads": torch.get_num_threads(),
            "ultralytics": ultralytics.__version__,
            "torch": torch.__version__,
        },
        "metrics": {"val": val_metrics, "test": test_metrics, "test_onnx": onnx_test},
        "sha256": hashlib.sha256(out.read_bytes()).hexdigest(),
        "size_bytes": out.stat().st_size,
    }
    # A fine-tune's history: the run that produced its starting checkpoint left its own record (its command and
    # figures) in its run folder, so the exported JSON lists every stage from the architecture yaml on.
    history = []
    init = Path(args.model)
    if init.suffix == ".pt":
        for parent in init.resolve().parents[:3]:
            record = parent / "secnav-train.json"
            if record.is_file():
                prev = json.loads(record.read_text())
                history = [*prev.get("history", []), {k: prev[k] for k in ("command", "metrics", "training")}]
                break
        else:
            history = [{"command": f"(initial weights {args.model}: no secnav-train.json found beside them)"}]
    info["history"] = history
    atomic_write_text(RUNS_DIR / args.name / "secnav-train.json", json.dumps(info, indent=2) + "\n")
    atomic_write_text(out.with_suffix(".json"), json.dumps(info, indent=2) + "\n")
    print(
        f"detector: {out} ({out.stat().st_size / 1e6:.1f} MB), test mAP50 {test_metrics['map50']:.3f}, "
        f"mAP50-95 {test_metrics['map50_95']:.3f} (ONNX {onnx_test['map50']:.3f} / {onnx_test['map50_95']:.3f}), "
        f"trained {train_s / 60:.1f} min"
    )
    return 0
