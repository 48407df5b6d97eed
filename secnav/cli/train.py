"""``secnav train-detector``: train the YOLO landmark detector offline and export it to ONNX."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    from secnav import detector_training

    p = sub.add_parser("train-detector", help="train the YOLO landmark detector offline and export it to ONNX")
    detector_training.add_arguments(p)
    p.set_defaults(func=detector_training.run)
