"""The walker's pose, shared by walkers, the localizer, the policies and the dynamics."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Pose:
    """Where a walker is: position [m] in the map frame, heading [rad, counter-clockwise
    from +x], floor."""

    x: float
    y: float
    heading_rad: float
    floor: int

    def distance_to(self, other: Pose) -> float:
        """Planar distance [m]; infinite between floors."""
        if other.floor != self.floor:
            return math.inf
        return math.hypot(other.x - self.x, other.y - self.y)
