"""``secnav battlefield``: regenerate the paper-style battlefield scene."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from secnav.cli.common import SEED, output_file
from secnav.description.resources import DEFAULT_SCENARIO, regenerate_target


def _cmd_battlefield(args: argparse.Namespace) -> int:
    from secnav.battlefield import BattlefieldError, BattlefieldParams, generate_with_stats, write

    params = BattlefieldParams() if args.seed is None else BattlefieldParams(seed=args.seed)
    try:
        result = generate_with_stats(params)
        write(args.out, params, result.scenario)
    except (BattlefieldError, OSError) as err:
        print(f"secnav battlefield: {err}", file=sys.stderr)
        return 1
    s = result.scenario
    stats = dict(s.generator)["stats"]
    print(
        f"wrote {args.out}: seed {params.seed}, {len(s.landmarks)} landmarks, {len(s.safe_paths)} paths,"
        f" {len(s.hazards)} hazards, {len(s.obstacles)} obstacles; fewest landmarks in range"
        f" {stats['min_landmarks_in_range']}, in view {stats['min_landmarks_in_view']}; same-class separation"
        f" {stats['same_class_separation_m']:g} m; attempt {result.attempts}, {result.seconds:.1f} s"
    )
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("battlefield", help="regenerate the paper-style battlefield scenario (YAML)")
    # The default seed is BattlefieldParams' own, resolved when the command runs (no numpy import to build the parser).
    p.add_argument("--seed", type=SEED, default=None, help="generator seed (default: BattlefieldParams.seed)")
    p.add_argument(
        "--out",
        type=lambda text: Path(output_file(text)),
        default=str(regenerate_target(DEFAULT_SCENARIO)),
        help="output file (default %(default)s)",
    )
    p.set_defaults(func=_cmd_battlefield)
