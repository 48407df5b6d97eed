"""The README's rendered pictures: a stereo pair with LanBLoc's detections, and its depth against the truth.

    .venv/bin/python experiments/figures.py [--path pc1-p1] [--at 12] [--out docs/images]

Puts the rover on the safe path ``--at`` metres from its start (heading along the path), renders the stereo pair
at the scenario's resolution, runs LanBLoc on it and writes:

- ``stereo_detections.png``: left | right, the left image with the detection boxes (green: used in the fix,
  yellow: ranged but unused, grey: no range) labelled with class and stereo range;
- ``depth.png``: LanBLoc's stereo depth (f·B / disparity, inside the boxes only) beside MuJoCo's ground-truth
  depth, same colour scale.

Both are written as palette PNGs (well under 300 KB each).
"""

from __future__ import annotations

import argparse
import io
import math
import sys
from pathlib import Path

import numpy as np

from secnav.description.resources import DEFAULT_SCENARIO
from secnav.files import atomic_write_bytes

COLOURS = {"used": (40, 220, 70), "unused": (240, 220, 0), "none": (160, 160, 160)}


def render_at(scenario, path_id: str, s_m: float):
    """The stereo pair, ground-truth depth and pose ``s_m`` along the path."""
    import mujoco

    from secnav.guidance.safe_path import build_safe_path
    from secnav.world.build import build_world, start_qpos
    from secnav.world.stereo_rig import StereoRig

    geometry = build_safe_path(scenario.path(path_id))
    p, q = geometry.point_at(s_m), geometry.point_at(min(s_m + 0.5, geometry.length_m))
    pose = (float(p[0]), float(p[1]), math.atan2(q[1] - p[1], q[0] - p[0]))
    world = build_world(scenario)
    data = mujoco.MjData(world.model)
    data.qpos[:] = start_qpos(world.model, scenario, pose)
    mujoco.mj_forward(world.model, data)
    with StereoRig(world.model) as rig:
        left, right = rig.render(data)
        depth = rig.render_depth(data)
    return left, right, depth, pose


def draw_detections(left: np.ndarray, result) -> np.ndarray:
    from PIL import Image, ImageDraw

    img = Image.fromarray(left)
    draw = ImageDraw.Draw(img)
    for obs in result.observations:
        range_m = getattr(obs.measurement, "range_m", None)
        kind = "none" if range_m is None else ("used" if obs.used else "unused")
        x0, y0, x1, y1 = (float(v) for v in obs.detection.box)
        draw.rectangle((x0, y0, x1, y1), outline=COLOURS[kind], width=2)
        label = f"{obs.detection.cls} {range_m:.1f} m" if range_m is not None else obs.detection.cls
        tx, ty = x0, max(0.0, y0 - 12)
        draw.rectangle(draw.textbbox((tx, ty), label), fill=(0, 0, 0))
        draw.text((tx, ty), label, fill=COLOURS[kind])
    return np.asarray(img)


def _palette_png(image: np.ndarray, colors: int = 192) -> bytes:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(image).quantize(colors=colors, dither=Image.Dither.NONE).save(buf, format="PNG", optimize=True)
    return buf.getvalue()


def depth_figure(stereo_depth: np.ndarray, true_depth: np.ndarray, max_m: float, title: str) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    h, w = true_depth.shape
    fig, axes = plt.subplots(1, 2, figsize=(10, 5 * h / w + 0.7), dpi=100, layout="constrained")
    shown = np.where(stereo_depth > 0, stereo_depth, np.nan)
    cmap = matplotlib.colormaps["turbo"].copy()
    cmap.set_bad("black")  # no disparity
    for ax, img, name in ((axes[0], shown, "LanBLoc stereo depth (inside the boxes)"), (axes[1], true_depth, "truth")):
        im = ax.imshow(np.clip(img, 0, max_m), cmap=cmap, vmin=0, vmax=max_m)
        ax.set_title(name, fontsize=9)
        ax.axis("off")
    fig.colorbar(im, ax=axes, fraction=0.025, label=f"depth (m, {max_m:g} = detection range or beyond)")
    fig.suptitle(title, fontsize=9)
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    plt.close(fig)
    from PIL import Image

    return _palette_png(np.asarray(Image.open(io.BytesIO(buf.getvalue())).convert("RGB")))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default=str(DEFAULT_SCENARIO))
    p.add_argument("--path", default="pc1-p1")
    p.add_argument("--at", type=float, default=12.0, help="metres along the path")
    p.add_argument("--out", default="docs/images")
    args = p.parse_args(argv)

    from secnav.description.scenario import load_scenario
    from secnav.episode import rig_calibration
    from secnav.perception.lanbloc import LanBLoc

    scenario = load_scenario(args.scenario)
    left, right, depth, pose = render_at(scenario, args.path, args.at)
    rig = rig_calibration(scenario)
    result = LanBLoc.from_scenario(scenario, rig=rig)(left, right, prior=pose)
    out = Path(args.out)
    pair = np.concatenate([draw_detections(left, result), np.zeros((left.shape[0], 8, 3), np.uint8), right], axis=1)
    atomic_write_bytes(out / "stereo_detections.png", _palette_png(pair))
    stereo = np.zeros(depth.shape, dtype=float)
    if result.disparity is not None:
        d = np.asarray(result.disparity, dtype=float)
        ok = np.isfinite(d) & (d > 0)
        stereo[ok] = float(rig.K[0][0]) * float(rig.baseline_m) / d[ok]
    fix = f"fix error {math.hypot(result.fix.x - pose[0], result.fix.y - pose[1]):.2f} m" if result.ok else "no fix"
    title = f"{args.path}, {args.at:g} m along; {len(result.observations)} detections, {fix}"
    atomic_write_bytes(out / "depth.png", depth_figure(stereo, depth, scenario.camera.max_range_m, title))
    for name in ("stereo_detections.png", "depth.png"):
        print(f"{out / name} ({(out / name).stat().st_size / 1024:.0f} KiB)")
    print(f"  {title}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
