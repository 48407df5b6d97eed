"""``secnav dataset``: a rendered, auto-labelled YOLO dataset."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    from secnav import datagen

    p = sub.add_parser("dataset", help="render an auto-labelled YOLO dataset (boxes from segmentation)")
    datagen.add_arguments(p)
    p.set_defaults(func=datagen.run)
