"""Camera geometry: pinhole intrinsics (sensor px) and the camera's mounting pose on the drone.

Used by the dataset builder (where the ball appears in each window), the baseline and the
tracker (projection of a 3-D ball state, depth from apparent size). Frames: ``base_link``
(REP 103: x forward, y left, z up) and the camera's optical frame (x right, y down, z
forward).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class CameraModel:
    """Event camera: pinhole intrinsics (sensor px) and mounting pose in base_link.

    Defaults: the simulator's GenX320-like camera (320 x 320, 70 deg horizontal FOV,
    6 cm in front of the drone centre, 2.5 cm left, 2 cm up, no rotation).
    """

    width: int = 320
    height: int = 320
    fx: float = 160.0 / math.tan(math.radians(35.0))
    fy: float = 160.0 / math.tan(math.radians(35.0))
    cx: float = 159.5
    cy: float = 159.5
    position: tuple[float, float, float] = (0.06, 0.025, 0.02)
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @classmethod
    def from_meta(cls, meta: dict[str, Any] | None) -> CameraModel:
        """From a recording's ``event_camera`` metadata (fields as here), else defaults."""
        cam = (meta or {}).get('event_camera')
        if not cam:
            return cls()
        keys = set(cls.__dataclass_fields__)
        fields: dict[str, Any] = {k: tuple(v) if isinstance(v, list) else v
                                  for k, v in cam.items() if k in keys}
        return cls(**fields)

    def rotation(self) -> np.ndarray:
        """R with p_base = R p_optical + position (optical: x right, y down, z forward)."""
        r, p, y = self.rpy
        cr, sr, cp, sp, cy, sy = (math.cos(r), math.sin(r), math.cos(p), math.sin(p),
                                  math.cos(y), math.sin(y))
        rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
        ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
        rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
        body_from_optical = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
        return rz @ ry @ rx @ body_from_optical
