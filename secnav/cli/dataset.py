"""``secnav dataset``: a rendered, auto-labelled YOLO dataset (:func:`secnav.datagen.generate_dataset`)."""

from __future__ import annotations

import argparse
from pathlib import Path

from secnav.cli.common import SEED, CliError, add_scenario_argument, integer, number, output_dir, parse_resolution
from secnav.description.messages import shown

MAX_IMAGES = 10_000_000
MAX_LABEL_RANGE_M = 10_000.0


def parse_split(text: str) -> tuple[float, float, float]:
    """``train,val,test`` fractions such as ``0.8,0.1,0.1``: three non-negative numbers, not all zero."""
    try:
        parts = tuple(float(v) for v in text.split(","))
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"expected three fractions such as 0.8,0.1,0.1, got {shown(text)}") from err
    # `not 0 <= p` also refuses NaN, which `p < 0` lets through; inf would make the shares NaN.
    if len(parts) != 3 or not all(0 <= p <= 1e6 for p in parts) or sum(parts) <= 0:
        raise argparse.ArgumentTypeError(
            f"expected three finite, non-negative fractions, not all zero, such as 0.8,0.1,0.1, got {shown(text)}"
        )
    return parts  # type: ignore[return-value]


def _cmd_dataset(args: argparse.Namespace) -> int:
    from secnav.description.scenario import load_scenario

    scenario = load_scenario(args.scenario)  # its errors before the simulator is imported
    out = Path(args.out)
    if out.is_dir() and any(out.iterdir()) and not args.overwrite:
        raise CliError(f"--out {out} exists and is not empty (pass --overwrite to replace it)")
    from secnav.datagen import DEFAULT_SPLIT, generate_dataset

    try:
        summary = generate_dataset(
            scenario,
            args.out,
            args.images,
            seed=args.seed,
            split=DEFAULT_SPLIT if args.split is None else args.split,
            resolution=args.resolution,
            progress=not args.quiet,
            overwrite=args.overwrite,
            # None: the generator's default range; 0: no limit.
            label_range_m="auto" if args.label_range is None else (args.label_range or None),
        )
    except (FileExistsError, RuntimeError) as err:  # an occupied --out, or a scenario with no free pose
        raise CliError(str(err)) from err
    print(
        f"dataset: {summary.out_dir}: {sum(summary.images.values())} images "
        f"({', '.join(f'{s} {n}' for s, n in summary.images.items())}), "
        f"{sum(summary.boxes.values())} boxes, {summary.images_per_s:.1f} img/s"
    )
    print(f"  boxes per class: {', '.join(f'{c} {n}' for c, n in summary.per_class.items())}")
    print(f"  skipped: {', '.join(f'{r} {n}' for r, n in summary.skipped.items())}")
    print(f"  {summary.out_dir / 'data.yaml'}")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    # No secnav.datagen import here: it brings MuJoCo, and building the parser must not (a bad option is refused
    # before any simulator module is loaded). Its defaults are resolved when the command runs.
    p = sub.add_parser("dataset", help="render an auto-labelled YOLO dataset (boxes from segmentation)")
    add_scenario_argument(p)
    p.add_argument("--images", type=integer(1, MAX_IMAGES), default=1000, help="images over all splits (default 1000)")
    p.add_argument("--out", type=output_dir, default="out/dataset", help="dataset folder (default out/dataset)")
    p.add_argument("--seed", type=SEED, default=0, help="random seed (default 0)")
    p.add_argument("--resolution", type=parse_resolution, default=(640, 480), help="WxH (default 640x480)")
    p.add_argument("--split", type=parse_split, default=None, help="train,val,test (default 0.8,0.1,0.1)")
    p.add_argument(
        "--label-range",
        type=number(0, MAX_LABEL_RANGE_M, unit="m"),
        default=None,
        help="label landmarks up to this range in m (default: secnav.datagen.LABEL_RANGE_FACTOR x the camera's "
        "max_range_m; 0 = no limit)",
    )
    p.add_argument("--overwrite", action="store_true", help="replace an existing, non-empty --out folder")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=_cmd_dataset)
