"""``secnav assets``: the landmark meshes, textures and manifest."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from secnav.cli.common import SEED, output_dir
from secnav.description.resources import ASSETS_DIR, regenerate_target


def _cmd_assets(args: argparse.Namespace) -> int:
    from secnav.description.catalog import MANIFEST_RELPATH
    from secnav.world.assets import generate_assets

    start = time.perf_counter()
    assets = generate_assets(args.out, args.seed)
    elapsed = time.perf_counter() - start
    manifest = json.loads((args.out / MANIFEST_RELPATH).read_text(encoding="utf-8"))
    faces = {e["class"]: e["faces"] for e in manifest["landmarks"]}
    print(f"{'class':<12} {'faces':>6} {'height_m':>9} {'footprint_m':>12}")
    for name, a in assets.items():
        print(f"{name:<12} {faces[name]:>6} {a.height_m:>9.2f} {a.footprint_radius_m:>12.2f}")
    print(f"wrote {len(assets)} landmarks + ground + hazard to {args.out} in {elapsed:.1f} s")
    return 0


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("assets", help="regenerate the landmark meshes, textures and manifest")
    p.add_argument(
        "--out",
        type=lambda text: Path(output_dir(text)),
        default=str(regenerate_target(ASSETS_DIR)),
        help="asset root (default: %(default)s)",
    )
    p.add_argument("--seed", type=SEED, default=0, help="texture seed (default: %(default)s)")
    p.set_defaults(func=_cmd_assets)
