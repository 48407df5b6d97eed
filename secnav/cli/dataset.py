"""``secnav dataset``: a rendered, auto-labelled YOLO dataset (:func:`secnav.datagen.generate_dataset`)."""

from __future__ import annotations

import argparse

from secnav.cli.common import CliError, add_scenario_argument, parse_resolution, positive_int


def parse_split(text: str) -> tuple[float, float, float]:
    """``train,val,test`` fractions such as ``0.8,0.1,0.1``: three non-negative numbers, not all zero."""
    try:
        parts = tuple(float(v) for v in text.split(","))
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"expected three fractions such as 0.8,0.1,0.1, got {text!r}") from err
    if len(parts) != 3 or min(parts) < 0 or sum(parts) <= 0:
        raise argparse.ArgumentTypeError(f"expected three non-negative fractions such as 0.8,0.1,0.1, got {text!r}")
    return parts  # type: ignore[return-value]


def _cmd_dataset(args: argparse.Namespace) -> int:
    from secnav.datagen import generate_dataset

    try:
        summary = generate_dataset(
            args.scenario,
            args.out,
            args.images,
            seed=args.seed,
            split=args.split,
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
    from secnav.datagen import DEFAULT_SPLIT, LABEL_RANGE_FACTOR

    p = sub.add_parser("dataset", help="render an auto-labelled YOLO dataset (boxes from segmentation)")
    add_scenario_argument(p)
    p.add_argument("--images", type=positive_int, default=1000, help="images over all splits (default 1000)")
    p.add_argument("--out", default="out/dataset", help="dataset folder (default out/dataset)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--resolution", type=parse_resolution, default=(640, 480), help="WxH (default 640x480)")
    p.add_argument("--split", type=parse_split, default=DEFAULT_SPLIT, help="train,val,test (default 0.8,0.1,0.1)")
    p.add_argument(
        "--label-range",
        type=float,
        default=None,
        help=f"label landmarks up to this range in m (default {LABEL_RANGE_FACTOR} x the camera's "
        "max_range_m; 0 = no limit)",
    )
    p.add_argument("--overwrite", action="store_true", help="replace an existing, non-empty --out folder")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=_cmd_dataset)
