"""``secnav eval-perception`` and ``secnav calibrate-sensor``: LanBLoc measured on rendered views."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    from secnav import perception_eval

    p = sub.add_parser("eval-perception", help="measure LanBLoc on rendered views (perception.json + plot)")
    perception_eval.add_eval_arguments(p)
    p.set_defaults(func=perception_eval.run_eval)

    p = sub.add_parser("calibrate-sensor", help="fit the model-perception sensor model from rendered views")
    perception_eval.add_calibrate_arguments(p)
    p.set_defaults(func=perception_eval.run_calibrate)
