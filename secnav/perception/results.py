"""What a localisation gives: per detection its landmark and range, and the fix with its heading.

Both perception modes produce these: :class:`secnav.perception.lanbloc.LanBLoc` from a stereo pair and
:class:`secnav.perception.sensor_model.SensorModel` from its error model; the navigator reads nothing else.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from secnav.perception.detector import Detection
from secnav.perception.stereo import NoRange, RangeBearing
from secnav.perception.trilateration import Fix, NoFix


@dataclass(frozen=True)
class LandmarkObservation:
    """One detection and what became of it: its landmark (None if unidentified) and range or why none."""

    detection: Detection
    landmark_id: str | None
    measurement: RangeBearing | NoRange  # from the rover's reference point
    used: bool = False


@dataclass(frozen=True)
class LanBLocResult:
    """A LanBLoc output. ``fix`` is a :class:`Fix` or a :class:`NoFix` with its reason."""

    fix: Fix | NoFix
    observations: tuple[LandmarkObservation, ...]
    heading: float | None = None
    heading_sigma: float | None = None
    timings: Mapping[str, float] = field(default_factory=dict)
    mode: str = "rendered"
    disparity: np.ndarray | None = field(default=None, repr=False, compare=False)  # (H, W) px, NaN off-box

    @property
    def ok(self) -> bool:
        return isinstance(self.fix, Fix)

    @property
    def landmarks_used(self) -> tuple[str, ...]:
        return self.fix.landmarks if isinstance(self.fix, Fix) else ()
