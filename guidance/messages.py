"""Message types shared by the guidance laws and their decision layers.

Every type here is a frozen dataclass validated at construction: a law never sees a NaN
range or a negative airspeed, because the object carrying it could not have been built.
Angles are radians, bearings positive to the right of the optical axis, roll positive
right wing down, pitch positive nose up.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum


def require_finite(name: str, value: float) -> None:
    """Raise ValueError naming `name` when `value` is NaN or infinite."""
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value!r}")


def require_positive(name: str, value: float) -> None:
    """Raise ValueError naming `name` when `value` is not a finite number > 0."""
    require_finite(name, value)
    if value <= 0.0:
        raise ValueError(f"{name} must be > 0, got {value!r}")


@dataclass(frozen=True)
class AttitudeSetpoint:
    """Roll and pitch the reactive tier asks the autopilot's inner loops to hold."""

    roll_rad: float
    pitch_rad: float
    time_s: float | None = None

    def __post_init__(self) -> None:
        require_finite("roll_rad", self.roll_rad)
        require_finite("pitch_rad", self.pitch_rad)
        if abs(self.roll_rad) >= math.pi / 2:
            raise ValueError(f"roll_rad must lie in (-pi/2, pi/2), got {self.roll_rad!r}")
        if abs(self.pitch_rad) >= math.pi / 2:
            raise ValueError(f"pitch_rad must lie in (-pi/2, pi/2), got {self.pitch_rad!r}")
        if self.time_s is not None:
            require_finite("time_s", self.time_s)


@dataclass(frozen=True)
class EdgeEstimate:
    """Estimated range (m) and bearing (rad) from the aircraft to one obstacle point.

    For a cylinder this is the tangent point of its edge (seed Fig 3.3: rho_hat, eta_hat);
    for the two-obstacle law it is the inner edge of the left or right obstacle.
    """

    range_m: float
    bearing_rad: float

    def __post_init__(self) -> None:
        require_finite("range_m", self.range_m)
        require_finite("bearing_rad", self.bearing_rad)
        if self.range_m < 0.0:
            raise ValueError(f"range_m must be >= 0, got {self.range_m!r}")
        if abs(self.bearing_rad) > math.pi:
            raise ValueError(f"bearing_rad must lie in [-pi, pi], got {self.bearing_rad!r}")


class PassSide(Enum):
    """Which side of an obstacle the aircraft flies past.

    LEFT: the aircraft goes left of the obstacle (obstacle on its right), holding the
    obstacle's left edge at +eta_d. RIGHT: the mirror image, right edge held at -eta_d.
    """

    LEFT = "left"
    RIGHT = "right"

    @property
    def sign(self) -> float:
        """+1 for LEFT (edge held right of the axis), -1 for RIGHT."""
        return 1.0 if self is PassSide.LEFT else -1.0
