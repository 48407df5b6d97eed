"""Train the landmark detector on a ``secnav dataset`` folder and export it to ONNX.

``secnav train-detector --data datasets/landmarks-v1 --out sim/assets/detector/landmarks.onnx`` runs
:func:`train_detector`.

An ultralytics YOLO model is built from its architecture yaml (``yolov8n.yaml``: no pretrained
weights can be downloaded here), trained on CPU fully offline (see :mod:`secnav.perception.offline`),
evaluated on the dataset's held-out ``test`` split, exported to ONNX and written next to a JSON file
(classes, image size, the training command, metrics, dataset seed). The runtime detector
(:mod:`secnav.perception.detector`) reads both; it needs onnxruntime only.

Needs the ``train`` extra: ``pip install -e .[train]``.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from secnav.description.resources import BUILD_DIR, DETECTOR_WEIGHTS, regenerate_target
from secnav.files import atomic_write_text
from secnav.perception import offline
from secnav.progress import Progress

RUNS_DIR = BUILD_DIR / "detector-runs"
DEFAULT_OUT = regenerate_target(DETECTOR_WEIGHTS)
"""The committed weights in a checkout; ``out/assets/detector/landmarks.onnx`` when installed."""


@dataclass(frozen=True)
class TrainingConfig:
    """One training run: the dataset, the architecture or checkpoint, the budget and where the ONNX goes.

    ``hours`` is ultralytics' ``time`` budget (it plans the learning-rate decay and the final no-mosaic epochs
    to fit); ``epochs`` only caps it. ``name`` is the run folder under :data:`RUNS_DIR`.
    """

    data: Path = Path("datasets/landmarks-v1")
    model: str = "yolov8n.yaml"
    epochs: int = 300
    hours: float = 0.8
    imgsz: int = 320
    batch: int = 16
    seed: int = 0
    out: Path = DEFAULT_OUT
    name: str = "landmarks"
    verbose: bool = True

    def __post_init__(self) -> None:
        if not 32 <= self.imgsz <= 1280 or self.imgsz % 32:
            raise ValueError(f"imgsz: {self.imgsz} must be a multiple of 32 in [32, 1280]")
        if not 0.01 <= self.hours <= 48:
            raise ValueError(f"hours: {self.hours} is outside [0.01, 48]")
        if self.epochs < 1 or self.batch < 1:
            raise ValueError("epochs and batch must be >= 1")

    @property
    def data_yaml(self) -> Path:
        path = Path(self.data) / "data.yaml"
        if not path.is_file():
            raise ValueError(f"{path}: not found; make a dataset first with `secnav dataset --out {self.data}`")
        return path


def _metrics(result: Any) -> dict[str, float]:
    return {"map50": round(float(result.box.map50), 4), "map50_95": round(float(result.box.map), 4)}


def train_detector(config: TrainingConfig, command: str) -> dict[str, Any]:
    """Train, evaluate and export the detector; write the ONNX file and its JSON beside it; return the JSON.

    ``command`` is recorded in the JSON (how to rerun this stage).
    """
    data_yaml = config.data_yaml
    offline.configure(verbose=config.verbose)
    started = time.perf_counter()
    trained = _train(config, data_yaml)
    train_s = time.perf_counter() - started
    common = dict(data=str(data_yaml.resolve()), imgsz=config.imgsz, batch=config.batch, plots=False, device="cpu")
    metrics = {
        "val": _metrics(trained.val(split="val", **common)),
        "test": _metrics(trained.val(split="test", **common)),
    }
    exported = Path(trained.export(format="onnx", imgsz=config.imgsz, simplify=True, dynamic=False, device="cpu"))
    from ultralytics import YOLO

    metrics["test_onnx"] = _metrics(YOLO(str(exported), task="detect").val(split="test", **common))
    out = Path(config.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(".onnx.tmp")
    shutil.copyfile(exported, tmp)
    os.replace(tmp, out)
    info = _record(config, command, trained, data_yaml, metrics, train_s)
    atomic_write_text(RUNS_DIR / config.name / "secnav-train.json", json.dumps(info, indent=2) + "\n")
    atomic_write_text(out.with_suffix(".json"), json.dumps(info, indent=2) + "\n")
    return info


def _train(config: TrainingConfig, data_yaml: Path) -> Any:
    """Train from the architecture yaml (or fine-tune a checkpoint); the best checkpoint as a YOLO model."""
    import ultralytics.utils.torch_utils as ul_torch_utils
    from ultralytics import YOLO

    # Ultralytics sets torch's threads to cpu_count - 1 when it selects the CPU: a single thread on 2 cores,
    # about half the speed. All cores train here (workers=0: no dataloader processes compete).
    ul_torch_utils.NUM_THREADS = os.cpu_count() or 1
    model = YOLO(config.model)
    bar = Progress(config.epochs, "epochs", quiet=not config.verbose)
    model.add_callback("on_fit_epoch_end", lambda trainer: _epoch_done(bar, trainer))
    with bar:
        model.train(
            data=str(data_yaml.resolve()),
            epochs=config.epochs,
            time=config.hours,
            imgsz=config.imgsz,
            batch=config.batch,
            nbs=config.batch,
            cache="ram",
            workers=0,
            amp=False,
            plots=False,
            device="cpu",
            seed=config.seed,
            deterministic=True,
            project=str(RUNS_DIR),
            name=config.name,
            exist_ok=True,
            verbose=config.verbose,
        )
    return YOLO(str(RUNS_DIR / config.name / "weights" / "best.pt"))


def _epoch_done(bar: Progress, trainer: Any) -> None:
    """Ultralytics' end of an epoch (training and validation). A time-limited run (``hours``) sets its number
    of epochs from the epochs' durations, so the total is read each time."""
    done = int(trainer.epoch) + 1  # the callback also runs after the final validation: count from the epoch
    bar.set_total(max(int(trainer.epochs), done))
    map50 = (getattr(trainer, "metrics", None) or {}).get("metrics/mAP50(B)")
    bar.update(done - bar.n, info=f"val mAP50 {map50:.3f}" if map50 is not None else "")


def _record(
    config: TrainingConfig, command: str, trained: Any, data_yaml: Path, metrics: dict, train_s: float
) -> dict[str, Any]:
    """The JSON written beside the weights: classes, image size, command, dataset, training, metrics, history."""
    import torch
    import ultralytics

    out = Path(config.out)
    manifest = json.loads((data_yaml.parent / "manifest.json").read_text())
    results_csv = RUNS_DIR / config.name / "results.csv"
    epochs_done = max(0, len(results_csv.read_text().splitlines()) - 1) if results_csv.is_file() else None
    names = trained.names
    return {
        "format": "ultralytics-yolo-onnx",
        "classes": [names[i] for i in sorted(names)],
        "imgsz": config.imgsz,
        "architecture": str(trained.model.yaml.get("yaml_file", config.model)),
        "initial_weights": config.model if config.model.endswith(".pt") else None,
        "command": command,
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
            "hours_budget": config.hours,
            "epochs_cap": config.epochs,
            "epochs_done": epochs_done,
            "batch": config.batch,
            "seed": config.seed,
            "wall_time_s": round(train_s, 1),
            "cpu_threads": torch.get_num_threads(),
            "ultralytics": ultralytics.__version__,
            "torch": torch.__version__,
        },
        "metrics": metrics,
        "sha256": hashlib.sha256(out.read_bytes()).hexdigest(),
        "size_bytes": out.stat().st_size,
        "history": _history(config.model),
    }


def _history(model: str) -> list[dict[str, Any]]:
    """A fine-tune's history: the run that produced its starting checkpoint left its own record (its command and
    figures) in its run folder, so the exported JSON lists every stage from the architecture yaml on."""
    init = Path(model)
    if init.suffix != ".pt":
        return []
    for parent in init.resolve().parents[:3]:
        record = parent / "secnav-train.json"
        if record.is_file():
            prev = json.loads(record.read_text())
            return [*prev.get("history", []), {k: prev[k] for k in ("command", "metrics", "training")}]
    return [{"command": f"(initial weights {model}: no secnav-train.json found beside them)"}]
