"""The seed's random city (2.1.4): a grid of rectangular buildings on flat terrain.

The seed's simulator varies street width, building width, mean building height and
building height variance. Here the city is `blocks_north` x `blocks_east` square
buildings of side `building_width_m`, separated by streets of `street_width_m`
(so the grid pitch is building + street); heights are drawn from a normal
distribution of mean `mean_height_m` and standard deviation `height_std_m`,
truncated below at `min_height_m` by redrawing (not clipping, which would pile
buildings up at the minimum). A height inside the optional band
[`no_roof_from_m`, `no_roof_to_m`] is redrawn too: the scanning-path guarantee (seed 2.2.1)
is a statement about the flight plane and needs every roof clear of the band around the
flight level (guidance.scanning_paths.VerticalClearance). With the band empty (the default,
to <= from) the city is exactly the one without it. `origin` is the south-west corner of
the first building. The same seed gives the same city.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sitl.world import Box, ColorName

_MAX_REDRAWS = 1000


@dataclass(frozen=True)
class CitySpec:
    """Parameters of a random city (lengths in metres)."""

    street_width_m: float = 20.0
    building_width_m: float = 20.0
    mean_height_m: float = 30.0
    height_std_m: float = 10.0
    blocks_north: int = 5
    blocks_east: int = 5
    origin_north_m: float = 0.0
    origin_east_m: float = 0.0
    seed: int = 0
    min_height_m: float = 3.0
    color: ColorName = "gray"
    no_roof_from_m: float = 0.0
    no_roof_to_m: float = 0.0

    def __post_init__(self) -> None:
        for name in ("street_width_m", "building_width_m", "mean_height_m", "height_std_m",
                     "origin_north_m", "origin_east_m", "min_height_m", "no_roof_from_m",
                     "no_roof_to_m"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"CitySpec.{name} must be finite")
        for name in ("street_width_m", "building_width_m", "mean_height_m", "min_height_m"):
            if not getattr(self, name) > 0.0:
                raise ValueError(f"CitySpec.{name} must be > 0, got {getattr(self, name)}")
        if self.height_std_m < 0.0:
            raise ValueError(f"CitySpec.height_std_m must be >= 0, got {self.height_std_m}")
        for name in ("blocks_north", "blocks_east"):
            if getattr(self, name) < 0:
                raise ValueError(f"CitySpec.{name} must be >= 0, got {getattr(self, name)}")
        if self.height_std_m == 0.0 and self.mean_height_m < self.min_height_m:
            raise ValueError("CitySpec.mean_height_m is below min_height_m with zero spread")
        if self.height_std_m == 0.0 and self.has_roof_band and \
                self.no_roof_from_m <= self.mean_height_m <= self.no_roof_to_m:
            raise ValueError("CitySpec.mean_height_m lies in the no-roof band with zero spread")

    @property
    def has_roof_band(self) -> bool:
        """Whether [no_roof_from_m, no_roof_to_m] excludes any height."""
        return self.no_roof_to_m > self.no_roof_from_m

    @property
    def pitch_m(self) -> float:
        """Distance between the centres of neighbouring buildings."""
        return self.building_width_m + self.street_width_m


def _heights(spec: CitySpec, count: int, rng: np.random.Generator) -> np.ndarray:
    heights = spec.mean_height_m + spec.height_std_m * rng.standard_normal(count)
    for _ in range(_MAX_REDRAWS):
        low = heights < spec.min_height_m
        if spec.has_roof_band:
            low |= (heights >= spec.no_roof_from_m) & (heights <= spec.no_roof_to_m)
        if not low.any():
            return heights
        heights[low] = spec.mean_height_m + spec.height_std_m * rng.standard_normal(low.sum())
    raise ValueError(
        "CitySpec: min_height_m and the no-roof band leave too little of the height spread"
    )


def generate_city(spec: CitySpec) -> tuple[Box, ...]:
    """The buildings of the city, row by row from the south-west corner (north index first)."""
    rng = np.random.default_rng(spec.seed)
    count = spec.blocks_north * spec.blocks_east
    heights = _heights(spec, count, rng)
    half = 0.5 * spec.building_width_m
    buildings = []
    for i in range(spec.blocks_north):
        for j in range(spec.blocks_east):
            buildings.append(
                Box(
                    north_m=spec.origin_north_m + half + i * spec.pitch_m,
                    east_m=spec.origin_east_m + half + j * spec.pitch_m,
                    length_m=spec.building_width_m,
                    width_m=spec.building_width_m,
                    yaw_rad=0.0,
                    height_m=float(heights[i * spec.blocks_east + j]),
                    color=spec.color,
                )
            )
    return tuple(buildings)
