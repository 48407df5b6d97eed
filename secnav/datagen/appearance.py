"""Everything random about a dataset image but its pose: lighting bands, :class:`Appearance`, image effects.

Lighting and appearance: sun azimuth, elevation, colour temperature and intensity, headlight ambient and
diffuse, sky gradient colours, ground tint, optional haze (fog), then image noise, blur and a JPEG round
trip. The ``train`` and ``val`` splits share one lighting distribution. The held-out ``test`` split has
*edge lighting*: sun elevation, colour temperature, sun intensity, ambient and headlight are all drawn
from bands disjoint from the train ones (low dusk sun or near-zenith sun, warm or cold light, dim or
glaring), see :data:`LIGHTING_BANDS`.
"""

from __future__ import annotations

import colorsys
import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

JPEG_QUALITY = 92
IMAGE_SUFFIX = ".jpg"

Band = tuple[tuple[float, float], ...]  # a union of closed intervals

LIGHTING_BANDS: dict[str, dict[str, Band]] = {
    # Drawn uniformly over the union of the intervals. Train (and val) and test are disjoint in
    # every parameter listed here.
    "train": {
        "sun_elevation_deg": ((25.0, 75.0),),
        "sun_temperature_k": ((4500.0, 7500.0),),
        "sun_intensity": ((0.55, 0.9),),
        "ambient": ((0.25, 0.4),),
        "headlight": ((0.2, 0.4),),
    },
    "test": {
        "sun_elevation_deg": ((8.0, 20.0), (80.0, 88.0)),
        "sun_temperature_k": ((2800.0, 4200.0), (8000.0, 11000.0)),
        "sun_intensity": ((0.35, 0.5), (0.95, 1.05)),
        "ambient": ((0.12, 0.2), (0.43, 0.5)),
        "headlight": ((0.1, 0.16), (0.43, 0.5)),
    },
}
SPLIT_LIGHTING = {"train": "train", "val": "train", "test": "test"}

SHARED_RANGES: dict[str, Any] = {
    # Same distribution in every split.
    "sun_azimuth_deg": (0.0, 360.0),
    "sky_zenith_hue_deg": (195.0, 225.0),
    "sky_zenith_saturation": (0.25, 0.6),
    "sky_zenith_value": (0.7, 0.95),
    "sky_horizon_mix": (0.5, 0.85),  # horizon = mix(zenith, whitish sun colour, this)
    "ambient_sky_tint": 0.25,  # ambient colour = mix(grey, sky zenith colour, this), same luminance
    "ground_brightness": (0.7, 1.0),
    "ground_channel_jitter": 0.06,  # +- per channel, on top of the brightness
    "haze_probability": 0.25,
    "haze_start_m": (40.0, 120.0),
    "haze_depth_m": (150.0, 400.0),  # fog end = start + this
    "noise_probability": 0.6,
    "noise_sigma": (0.5, 4.0),  # grey levels, Gaussian, per pixel and channel
    "blur_probability": 0.25,
    "blur_sigma_px": (0.4, 1.0),  # scaled with image size
    "jpeg_degrade_probability": 0.2,
    "jpeg_degrade_quality": (50, 85),  # one extra JPEG round trip before the final quality-92 save
}


def uniform_band(rng: np.random.Generator, band: Band) -> float:
    """Uniform over a union of intervals."""
    widths = np.array([hi - lo for lo, hi in band], dtype=float)
    k = int(rng.choice(len(band), p=widths / widths.sum())) if len(band) > 1 else 0
    lo, hi = band[k]
    return float(rng.uniform(lo, hi))


def in_band(value: float, band: Band, tol: float = 1e-9) -> bool:
    return any(lo - tol <= value <= hi + tol for lo, hi in band)


def luminance(rgb: np.ndarray) -> float:
    """Relative luminance of linear RGB (Rec. 709 weights)."""
    return float(0.2126 * rgb[0] + 0.7152 * rgb[1] + 0.0722 * rgb[2])


def colour_temperature_rgb(kelvin: float) -> np.ndarray:
    """Linear RGB of a black body at ``kelvin`` (Tanner Helland's fit), scaled to unit luminance."""
    t = kelvin / 100.0
    r = 255.0 if t <= 66 else 329.698727446 * (t - 60) ** -0.1332047592
    g = 99.4708025861 * math.log(t) - 161.1195681661 if t <= 66 else 288.1221695283 * (t - 60) ** -0.0755148492
    if t >= 66:
        b = 255.0
    elif t <= 19:
        b = 0.0
    else:
        b = 138.5177312231 * math.log(t - 10) - 305.0447927307
    rgb = np.clip(np.array([r, g, b]), 0.0, 255.0) / 255.0
    return rgb / luminance(rgb)


@dataclass(frozen=True)
class Appearance:
    """Everything random about an image except the pose."""

    sun_azimuth_deg: float = 216.9
    sun_elevation_deg: float = 62.9
    sun_temperature_k: float = 5500.0
    sun_intensity: float = 0.72
    ambient: float = 0.35
    headlight: float = 0.35
    sky_zenith: tuple[float, float, float] = (0.55, 0.7, 0.9)
    sky_horizon: tuple[float, float, float] = (0.95, 0.95, 1.0)
    ground_tint: tuple[float, float, float] = (1.0, 1.0, 1.0)
    haze_start_m: float = 0.0  # 0: no haze
    haze_end_m: float = 0.0
    noise_sigma: float = 0.0
    blur_sigma_px: float = 0.0
    jpeg_degrade_quality: int = 0  # 0: no extra round trip
    noise_offset: tuple[int, int] = (0, 0)  # where the noise patch is cut from the bank

    @property
    def sun_rgb(self) -> np.ndarray:
        return colour_temperature_rgb(self.sun_temperature_k)

    @property
    def sun_direction(self) -> np.ndarray:
        """Direction the sunlight travels (world frame)."""
        az, el = math.radians(self.sun_azimuth_deg), math.radians(self.sun_elevation_deg)
        return -np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])

    @property
    def ambient_rgb(self) -> np.ndarray:
        """Ambient light: grey tinted towards the sky's zenith colour at equal luminance, times ``ambient``."""
        zenith = np.asarray(self.sky_zenith)
        tint = SHARED_RANGES["ambient_sky_tint"]
        return self.ambient * ((1 - tint) + tint * zenith / max(luminance(zenith), 1e-6))

    @property
    def hazy(self) -> bool:
        return self.haze_end_m > 0

    def row(self) -> dict[str, Any]:
        """The fields as CSV columns: colours split into ``_r/_g/_b``, the noise offset into ``_y/_x``."""
        out: dict[str, Any] = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, tuple):
                for suffix, item in zip(("r", "g", "b") if len(v) == 3 else ("y", "x"), v, strict=True):
                    out[f"{f.name}_{suffix}"] = item
            else:
                out[f.name] = v
        return out


def sample_appearance(rng: np.random.Generator, lighting: str, noise_margin: int = 0, scale: float = 1.0) -> Appearance:
    """Draw an :class:`Appearance` with lighting from ``LIGHTING_BANDS[lighting]``.

    ``noise_margin``: how far the noise patch may be offset in the noise bank; ``scale``: the image size
    relative to 640x480 (linear), which scales the blur.
    """
    sh = SHARED_RANGES
    light = {name: uniform_band(rng, band) for name, band in LIGHTING_BANDS[lighting].items()}
    sun = colour_temperature_rgb(light["sun_temperature_k"])
    hue = rng.uniform(*sh["sky_zenith_hue_deg"]) / 360.0
    zenith = np.array(
        colorsys.hsv_to_rgb(hue, rng.uniform(*sh["sky_zenith_saturation"]), rng.uniform(*sh["sky_zenith_value"]))
    )
    whitish = 0.6 + 0.4 * sun / sun.max()
    horizon = np.clip(zenith + rng.uniform(*sh["sky_horizon_mix"]) * (whitish - zenith), 0.0, 1.0)
    ground = rng.uniform(*sh["ground_brightness"]) + rng.uniform(-1, 1, 3) * sh["ground_channel_jitter"]
    ground = np.clip(ground, 0.0, 1.0)
    haze_start = haze_end = 0.0
    if rng.random() < sh["haze_probability"]:
        haze_start = rng.uniform(*sh["haze_start_m"])
        haze_end = haze_start + rng.uniform(*sh["haze_depth_m"])
    noise = rng.uniform(*sh["noise_sigma"]) if rng.random() < sh["noise_probability"] else 0.0
    blur = rng.uniform(*sh["blur_sigma_px"]) * scale if rng.random() < sh["blur_probability"] else 0.0
    lo_q, hi_q = sh["jpeg_degrade_quality"]
    jpeg = int(rng.integers(lo_q, hi_q + 1)) if rng.random() < sh["jpeg_degrade_probability"] else 0
    offset = tuple(int(v) for v in rng.integers(0, noise_margin + 1, 2)) if noise_margin else (0, 0)
    return Appearance(
        sun_azimuth_deg=float(rng.uniform(*sh["sun_azimuth_deg"])),
        sun_elevation_deg=light["sun_elevation_deg"],
        sun_temperature_k=light["sun_temperature_k"],
        sun_intensity=light["sun_intensity"],
        ambient=light["ambient"],
        headlight=light["headlight"],
        sky_zenith=tuple(float(v) for v in zenith),  # type: ignore[arg-type]
        sky_horizon=tuple(float(v) for v in horizon),  # type: ignore[arg-type]
        ground_tint=tuple(float(v) for v in ground),  # type: ignore[arg-type]
        haze_start_m=float(haze_start),
        haze_end_m=float(haze_end),
        noise_sigma=float(noise),
        blur_sigma_px=float(blur),
        jpeg_degrade_quality=jpeg,
        noise_offset=offset,  # type: ignore[arg-type]
    )


def apply_effects(image: np.ndarray, look: Appearance, noise_bank: np.ndarray | None = None) -> np.ndarray:
    """Image-space effects (blur, sensor noise, JPEG round trip) on an RGB uint8 image."""
    import cv2

    out = image
    if look.blur_sigma_px > 0:
        out = cv2.GaussianBlur(out, (0, 0), look.blur_sigma_px)
    if look.noise_sigma > 0 and noise_bank is not None:
        h, w = out.shape[:2]
        oy, ox = look.noise_offset
        patch = noise_bank[oy : oy + h, ox : ox + w]
        noisy = cv2.scaleAdd(patch, float(look.noise_sigma), out.astype(np.float32))
        out = np.clip(noisy, 0, 255, out=noisy).astype(np.uint8)
    if look.jpeg_degrade_quality:
        out = decode_jpeg(encode_jpeg(out, look.jpeg_degrade_quality))
    return np.ascontiguousarray(out)


def encode_jpeg(image: np.ndarray, quality: int = JPEG_QUALITY) -> bytes:
    """JPEG bytes of an RGB uint8 image."""
    import cv2

    ok, enc = cv2.imencode(IMAGE_SUFFIX, np.ascontiguousarray(image[..., ::-1]), [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise RuntimeError("JPEG encoding failed")
    return enc.tobytes()


def decode_jpeg(data: bytes) -> np.ndarray:
    """RGB uint8 image from JPEG bytes."""
    import cv2

    return cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_COLOR)[..., ::-1]
