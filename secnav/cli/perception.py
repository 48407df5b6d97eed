"""``secnav eval-perception`` and ``secnav calibrate-sensor``: LanBLoc measured on rendered views."""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from secnav.cli.common import (
    SEED,
    CliError,
    add_scenario_argument,
    dataset_dir,
    input_file,
    integer,
    number,
    output_dir,
    output_file,
    parse_resolution,
)
from secnav.description.resources import DETECTOR_WEIGHTS, SENSOR_MODEL, regenerate_target

MAX_VIEWS = 1_000_000

if TYPE_CHECKING:
    from secnav.description.scenario import Scenario
    from secnav.perception.detector import OnnxDetector


def _common_args(p: argparse.ArgumentParser, default_views: int) -> None:
    add_scenario_argument(p)
    help_views = f"rendered views (default {default_views})"
    p.add_argument("--views", type=integer(1, MAX_VIEWS), default=default_views, help=help_views)
    p.add_argument("--seed", type=SEED, default=0)
    p.add_argument("--resolution", type=parse_resolution, default=None, help="WxH (default: the scenario's)")
    p.add_argument("--weights", type=input_file, default=None, help="detector ONNX (default: the committed weights)")
    p.add_argument("--quiet", action="store_true")


def _setup(args: argparse.Namespace) -> tuple[Scenario, OnnxDetector, Path]:
    """The scenario (with ``--resolution`` applied), the detector and its weights' path."""
    from secnav.description.scenario import load_scenario
    from secnav.perception.detector import OnnxDetector

    scenario = load_scenario(args.scenario)
    if args.resolution:
        scenario = dataclasses.replace(
            scenario, camera=dataclasses.replace(scenario.camera, resolution=args.resolution)
        )
    weights = Path(args.weights) if args.weights else DETECTOR_WEIGHTS
    try:
        detector = OnnxDetector(weights)
    except Exception as err:  # onnxruntime has its own exception types for a file that is not a model
        raise CliError(f"--weights {weights}: cannot load the detector: {err}") from err
    return scenario, detector, weights


def _cmd_eval(args: argparse.Namespace) -> int:
    scenario, detector, weights = _setup(args)  # the scenario's errors before the simulator is imported
    from secnav import perception_eval

    out = Path(args.out)
    result = perception_eval.evaluate(
        scenario,
        args.views,
        args.seed,
        detector,
        weights,
        Path(args.data) if args.data else None,
        out,
        scenario_file=args.scenario,
        progress=not args.quiet,
        fix_method=args.fix_method,
        bearing_sigma_deg=args.bearing_sigma_deg,
    )
    print(f"perception: {out / 'perception.json'}, {out / 'range_error.png'}, {out / 'fix_error.png'}")
    print(f"  mAP50 {result['map50']}, mAP50-95 {result['map50_95']} ({result['map_source']})")
    print(
        f"  fix rate {result['fix_rate']:.3f}, RMSE x {result['localization_rmse_x_m']} m, "
        f"y {result['localization_rmse_y_m']} m over {result['views']} views"
    )
    for key, b in result["range_error"].items():
        if b.get("n"):
            print(
                f"  range {key:>5} m: n {b['n']:4d}  median {b['median_rel_pct']:.2f} %  p95 {b['p95_rel_pct']:.2f} %  "
                f"detected {b['detected_share']:.2f}"
            )
    z = result["range_sigma_by_class"]
    if z:
        worst = sorted(z, key=lambda c: -z[c]["rms_z"])[:3]
        print(
            "  range error / reported sigma, RMS (1: honest): "
            + ", ".join(f"{c} {z[c]['rms_z']:.2f}" for c in worst)
            + f" (largest of {len(z)} classes; every class in perception.json)"
        )
    print(f"  latency (median ms): {result['latency_median_ms']}")
    for method, f in result["fix_methods"].items():
        print(
            f"  {method:>13}: fix rate {f['fix_rate']:.3f}, RMSE x {f['localization_rmse_x_m']} m, "
            f"y {f['localization_rmse_y_m']} m, p95 {f['localization_p95_m']} m, heading RMSE "
            f"{f['heading_rmse_deg']} deg, outlier left out {f['outlier_excluded']}"
        )
    return 0


def _cmd_calibrate(args: argparse.Namespace) -> int:
    scenario, detector, weights = _setup(args)  # the scenario's errors before the simulator is imported
    from secnav import perception_eval

    params = perception_eval.calibrate(
        scenario,
        args.views,
        args.seed,
        detector,
        weights,
        command="secnav calibrate-sensor " + " ".join(sys.argv[2:]),
        progress=not args.quiet,
    )
    params.to_json(args.out)
    records = params.fit_info["records"]
    print(f"sensor model: {args.out} from {args.views} views ({records} visible-landmark records)")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("eval-perception", help="measure LanBLoc on rendered views (perception.json + plot)")
    _common_args(p, 300)
    p.add_argument("--out", type=output_dir, default="out/perception")
    p.add_argument(
        "--data",
        type=dataset_dir,
        default=None,
        help="dataset folder: measure mAP on its test split (needs ultralytics)",
    )
    p.add_argument(
        "--fix-method",
        choices=("trilateration", "resection", "both"),
        default="trilateration",
        help="how LanBLoc turns identified landmarks into a fix: the paper's trilateration (default), resection "
        "from ranges and bearings, or both on the same views",
    )
    p.add_argument(
        "--bearing-sigma-deg",
        type=number(0, 45, open_lo=True, unit="deg"),
        default=None,
        help="resection's bearing standard deviation in degrees (default 0.25, see docs/perception.md)",
    )
    p.set_defaults(func=_cmd_eval)

    p = sub.add_parser("calibrate-sensor", help="fit the model-perception sensor model from rendered views")
    _common_args(p, 400)
    p.add_argument(
        "--out", type=output_file, default=str(regenerate_target(SENSOR_MODEL)), help="(default %(default)s)"
    )
    p.set_defaults(func=_cmd_calibrate)
