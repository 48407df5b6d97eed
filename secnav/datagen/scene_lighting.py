"""Putting an :class:`~secnav.datagen.appearance.Appearance` on a MuJoCo model, and taking it off again.

The sun light, the headlight, the ground material's tint, the fog and the gradient skybox's colours are
model fields; :class:`SceneLighting` writes them per image and restores the originals on :meth:`~SceneLighting.restore`.
The skybox is a texture: after its texels change it is re-uploaded through the rig, which is why datasets
render from a world recompiled by :func:`with_small_sky`.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import mujoco
import numpy as np

from secnav.datagen.appearance import Appearance
from secnav.world.build import World
from secnav.world.stereo_rig import StereoRig

SKY_TEXTURE_PX = 64  # per cube face: the gradient is smooth, and re-uploading 256 px faces costs ~9 ms


def with_small_sky(world: World) -> World:
    """The world recompiled with a smaller gradient skybox, so that re-colouring it per image is cheap."""
    try:
        sky = world.spec.texture("sky")
    except Exception:
        return world
    if sky is None or sky.builtin != mujoco.mjtBuiltin.mjBUILTIN_GRADIENT or sky.width <= SKY_TEXTURE_PX:
        return world
    sky.width = sky.height = SKY_TEXTURE_PX
    return replace(world, model=world.spec.compile())


class SceneLighting:
    """Applies appearances to ``world.model`` (its ``sun`` light, ``ground`` material and ``sky`` texture)."""

    def __init__(self, world: World, rig: StereoRig) -> None:
        m = self.model = world.model
        self.rig = rig
        self.sun = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_LIGHT, "sun")
        self.ground_mat = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_MATERIAL, "ground")
        self.sky = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_TEXTURE, "sky")
        self._saved: dict[str, Any] = {
            "light_dir": m.light_dir.copy(),
            "light_diffuse": m.light_diffuse.copy(),
            "headlight_ambient": m.vis.headlight.ambient.copy(),
            "headlight_diffuse": m.vis.headlight.diffuse.copy(),
            "mat_rgba": m.mat_rgba.copy(),
            "fog": (float(m.vis.map.fogstart), float(m.vis.map.fogend), m.vis.rgba.fog.copy()),
            "tex_data": None,
        }
        # Per texel and channel: the blend weight 0..255 (horizon..zenith) of the gradient skybox.
        self._sky_index: np.ndarray | None = None
        if self.sky >= 0 and int(m.tex_nchannel[self.sky]) == 3:
            self._sky_slice, weight = self._sky_gradient(world)
            index = np.rint(weight * 255.0).astype(np.uint8)
            self._sky_index = np.ascontiguousarray(np.repeat(index[:, None], 3, axis=1).reshape(-1, 1, 3))
            self._saved["tex_data"] = m.tex_data[self._sky_slice].copy()

    def _sky_gradient(self, world: World) -> tuple[slice, np.ndarray]:
        """Per-texel blend weight of the model's gradient skybox: 1 at its rgb1 (zenith), 0 at rgb2."""
        m = self.model
        n = int(m.tex_width[self.sky] * m.tex_height[self.sky] * m.tex_nchannel[self.sky])
        adr = int(m.tex_adr[self.sky])
        sl = slice(adr, adr + n)
        texels = m.tex_data[sl].reshape(-1, int(m.tex_nchannel[self.sky]))[:, :3].astype(float) / 255.0
        try:
            tex = world.spec.texture("sky")
            c1, c2 = np.asarray(tex.rgb1, dtype=float), np.asarray(tex.rgb2, dtype=float)
        except Exception:  # no spec: take the extreme texels
            lum = texels @ [0.2126, 0.7152, 0.0722]
            c1, c2 = texels[lum.argmin()], texels[lum.argmax()]
        axis = c1 - c2
        weight = np.clip((texels - c2) @ axis / max(float(axis @ axis), 1e-12), 0.0, 1.0)
        return sl, weight.astype(np.float32)

    def apply(self, look: Appearance) -> None:
        m = self.model
        if self.sun >= 0:
            m.light_dir[self.sun] = look.sun_direction
            m.light_diffuse[self.sun] = look.sun_intensity * look.sun_rgb
        m.vis.headlight.ambient[:] = look.ambient_rgb
        m.vis.headlight.diffuse[:] = look.headlight
        if self.ground_mat >= 0:
            m.mat_rgba[self.ground_mat, :3] = look.ground_tint
        if look.hazy:
            # The fog stays set on a look without haze: renders draw fog only when asked (render_rgb(fog=...)).
            extent = float(m.stat.extent)
            m.vis.map.fogstart = look.haze_start_m / extent
            m.vis.map.fogend = look.haze_end_m / extent
            m.vis.rgba.fog[:3] = look.sky_horizon
        if self._sky_index is not None:
            self._recolour_sky(np.asarray(look.sky_zenith), np.asarray(look.sky_horizon))

    def _recolour_sky(self, zenith: np.ndarray, horizon: np.ndarray) -> None:
        import cv2

        levels = np.linspace(0.0, 1.0, 256)[:, None]
        lut = np.clip(np.rint((horizon + levels * (zenith - horizon)) * 255.0), 0, 255).astype(np.uint8)
        self.model.tex_data[self._sky_slice] = cv2.LUT(self._sky_index, lut.reshape(1, 256, 3)).reshape(-1)
        self.rig.upload_texture(self.sky)

    def restore(self) -> None:
        """Put the model's own lighting, ground tint, fog and sky texels back (not re-uploaded)."""
        m, s = self.model, self._saved
        m.light_dir[:] = s["light_dir"]
        m.light_diffuse[:] = s["light_diffuse"]
        m.vis.headlight.ambient[:] = s["headlight_ambient"]
        m.vis.headlight.diffuse[:] = s["headlight_diffuse"]
        m.mat_rgba[:] = s["mat_rgba"]
        m.vis.map.fogstart, m.vis.map.fogend = s["fog"][0], s["fog"][1]
        m.vis.rgba.fog[:] = s["fog"][2]
        if s["tex_data"] is not None:
            m.tex_data[self._sky_slice] = s["tex_data"]
