"""Landmark detection: the committed YOLO weights run with onnxruntime (no torch needed), or through ultralytics.

The weights are ``sim/assets/detector/landmarks.onnx``, trained by ``secnav train-detector`` on the testbed's
own renders (:mod:`secnav.detector_training`); ``landmarks.json`` beside them names the classes, the input
size, the training command and the measured mAP.

:class:`OnnxDetector` is the runtime path. It reproduces ultralytics' own pre- and post-processing so that
both backends give the same boxes (``tests/test_detector.py`` checks it on rendered views):

- letterbox: scale to fit ``imgsz`` x ``imgsz`` keeping the aspect ratio (bilinear), pad centred with grey
  114, RGB, [0, 1], NCHW float32;
- the raw output is ``(1, 4 + nc, anchors)`` with box centre/size in input pixels and per-class scores (no
  objectness): keep anchors whose best class score exceeds ``conf``, class-aware NMS at ``iou``, at most
  ``max_det`` boxes, then undo the letterbox and clip to the image.

:class:`UltralyticsDetector` runs the same weights (or a ``.pt`` checkpoint) through ``ultralytics.YOLO``
after :func:`secnav.perception.offline.configure`; it needs the ``train`` extra.

Images are RGB ``uint8`` arrays (H, W, 3), as MuJoCo renders them. Boxes are ``(x1, y1, x2, y2)`` in the
continuous pixel coordinates of :mod:`secnav.perception.stereo`.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import cv2
import numpy as np

from secnav.description.resources import DETECTOR_WEIGHTS
from secnav.perception.stereo import Box

DEFAULT_CONF = 0.25
DEFAULT_IOU = 0.6
MAX_DET = 100
_PAD_VALUE = 114  # ultralytics' letterbox grey


@dataclass(frozen=True)
class Detection:
    """One detected landmark: class name and index, box in pixels, confidence in [0, 1]."""

    cls: str
    class_id: int
    box: Box
    score: float


@dataclass(frozen=True)
class DetectorInfo:
    """What ``landmarks.json`` says about the weights."""

    classes: tuple[str, ...]
    imgsz: int
    metrics: dict[str, Any]
    command: str

    @classmethod
    def load(cls, weights: str | Path) -> DetectorInfo:
        path = Path(weights).with_suffix(".json")
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise FileNotFoundError(
                f"{path}: detector metadata not found; train and export with `secnav train-detector`"
            ) from None
        for key in ("classes", "imgsz"):
            if key not in data:
                raise ValueError(f"{path}: missing field {key!r}")
        if not isinstance(data["imgsz"], int) or not 32 <= data["imgsz"] <= 1280:
            raise ValueError(f"{path}: imgsz: {data['imgsz']!r} is not an integer in [32, 1280]")
        return cls(tuple(data["classes"]), data["imgsz"], data.get("metrics", {}), data.get("command", ""))


class Detector(Protocol):
    """Anything that turns an RGB image into detections."""

    classes: tuple[str, ...]

    def __call__(self, image: np.ndarray) -> list[Detection]: ...


def letterbox(image: np.ndarray, size: int) -> tuple[np.ndarray, float, tuple[int, int]]:
    """``image`` scaled into a ``size`` x ``size`` canvas as ultralytics' ``LetterBox`` does.

    Returns the canvas, the scale factor and the (left, top) padding in pixels.
    """
    h, w = image.shape[:2]
    r = min(size / h, size / w)
    new_w, new_h = round(w * r), round(h * r)
    dw, dh = (size - new_w) / 2, (size - new_h) / 2
    if (w, h) != (new_w, new_h):
        image = cv2.resize(image, (new_w, new_h), interpolation=cv2.INTER_LINEAR)
    top, bottom = round(dh - 0.1), round(dh + 0.1)
    left, right = round(dw - 0.1), round(dw + 0.1)
    canvas = cv2.copyMakeBorder(image, top, bottom, left, right, cv2.BORDER_CONSTANT, value=(_PAD_VALUE,) * 3)
    return canvas, r, (left, top)


def decode(
    output: np.ndarray,
    classes: Sequence[str],
    scale: float,
    pad: tuple[int, int],
    image_shape: tuple[int, int],
    conf: float = DEFAULT_CONF,
    iou: float = DEFAULT_IOU,
    max_det: int = MAX_DET,
) -> list[Detection]:
    """Detections from a raw YOLOv8 head output ``(1, 4 + nc, anchors)`` (see the module docstring)."""
    pred = np.asarray(output, dtype=np.float32)[0]
    nc = pred.shape[0] - 4
    if nc != len(classes):
        raise ValueError(f"model output has {nc} classes, the metadata names {len(classes)}")
    scores = pred[4:]
    class_ids = scores.argmax(axis=0)
    best = scores[class_ids, np.arange(scores.shape[1])]
    keep = best > conf
    if not keep.any():
        return []
    cxcywh, best, class_ids = pred[:4, keep].T, best[keep], class_ids[keep]
    xyxy = np.concatenate([cxcywh[:, :2] - cxcywh[:, 2:] / 2, cxcywh[:, :2] + cxcywh[:, 2:] / 2], axis=1)
    # Class-aware NMS as ultralytics does it: offset each class's boxes so that classes never overlap.
    offset = class_ids[:, None].astype(np.float32) * 7680.0
    shifted = xyxy + offset
    xywh = np.concatenate([shifted[:, :2], shifted[:, 2:] - shifted[:, :2]], axis=1)
    idx = cv2.dnn.NMSBoxes(xywh.tolist(), best.tolist(), conf, iou)
    idx = np.asarray(idx, dtype=int).reshape(-1)
    idx = idx[np.argsort(-best[idx], kind="stable")][:max_det]
    h, w = image_shape
    left, top = pad
    out = []
    for i in idx:
        x1, y1, x2, y2 = xyxy[i]
        box = (
            float(np.clip((x1 - left) / scale, 0, w)),
            float(np.clip((y1 - top) / scale, 0, h)),
            float(np.clip((x2 - left) / scale, 0, w)),
            float(np.clip((y2 - top) / scale, 0, h)),
        )
        out.append(Detection(classes[int(class_ids[i])], int(class_ids[i]), box, float(best[i])))
    return out


class OnnxDetector:
    """The landmark detector on onnxruntime (CPU).

    Parameters
    ----------
    weights
        ONNX file with a ``.json`` of the same name beside it (see :class:`DetectorInfo`).
    conf, iou
        Score threshold and NMS IoU threshold.
    threads
        onnxruntime intra-op threads (default: all cores, at most 2 — more costs more than it gives at 320 px).
    """

    def __init__(
        self,
        weights: str | Path = DETECTOR_WEIGHTS,
        conf: float = DEFAULT_CONF,
        iou: float = DEFAULT_IOU,
        threads: int | None = None,
    ) -> None:
        import onnxruntime as ort

        if not 0.0 <= conf < 1.0 or not 0.0 < iou <= 1.0:
            raise ValueError(f"conf must be in [0, 1) and iou in (0, 1], got {conf}, {iou}")
        self.weights = Path(weights)
        if not self.weights.is_file():
            raise FileNotFoundError(f"{self.weights}: detector weights not found; run `secnav train-detector`")
        self.info = DetectorInfo.load(self.weights)
        self.classes = self.info.classes
        self.imgsz = self.info.imgsz
        self.conf, self.iou = conf, iou
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = threads or min(2, os.cpu_count() or 1)
        opts.inter_op_num_threads = 1
        opts.log_severity_level = 3
        self._session = ort.InferenceSession(str(self.weights), opts, providers=["CPUExecutionProvider"])
        self._input = self._session.get_inputs()[0].name

    def preprocess(self, image: np.ndarray) -> tuple[np.ndarray, float, tuple[int, int]]:
        _check_image(image)
        canvas, scale, pad = letterbox(image, self.imgsz)
        blob = np.ascontiguousarray(canvas.transpose(2, 0, 1)[None], dtype=np.float32) / 255.0
        return blob, scale, pad

    def __call__(self, image: np.ndarray) -> list[Detection]:
        blob, scale, pad = self.preprocess(image)
        (output,) = self._session.run(None, {self._input: blob})
        return decode(output, self.classes, scale, pad, image.shape[:2], self.conf, self.iou)


class UltralyticsDetector:
    """The same detector through ``ultralytics.YOLO`` (needs the ``train`` extra), offline."""

    def __init__(
        self, weights: str | Path = DETECTOR_WEIGHTS, conf: float = DEFAULT_CONF, iou: float = DEFAULT_IOU
    ) -> None:
        from secnav.perception import offline

        offline.configure()
        from ultralytics import YOLO

        self.weights = Path(weights)
        info = DetectorInfo.load(self.weights if self.weights.suffix == ".onnx" else DETECTOR_WEIGHTS)
        self.classes, self.imgsz = info.classes, info.imgsz
        self.conf, self.iou = conf, iou
        self._model = YOLO(str(self.weights), task="detect")

    def __call__(self, image: np.ndarray) -> list[Detection]:
        _check_image(image)
        # ultralytics takes OpenCV's BGR order for arrays.
        (result,) = self._model.predict(
            np.ascontiguousarray(image[..., ::-1]),
            imgsz=self.imgsz,
            conf=self.conf,
            iou=self.iou,
            max_det=MAX_DET,
            device="cpu",
            verbose=False,
        )
        boxes = result.boxes
        out = []
        for xyxy, c, s in zip(boxes.xyxy.tolist(), boxes.cls.tolist(), boxes.conf.tolist(), strict=True):
            out.append(Detection(self.classes[int(c)], int(c), tuple(float(v) for v in xyxy), float(s)))
        return out


def _check_image(image: np.ndarray) -> None:
    if not (isinstance(image, np.ndarray) and image.ndim == 3 and image.shape[2] == 3 and image.dtype == np.uint8):
        raise ValueError(
            f"expected an RGB uint8 image of shape (H, W, 3), got {getattr(image, 'dtype', type(image))} "
            f"{getattr(image, 'shape', '')}"
        )
