"""The ``[gcs] gains`` of the vision avoidance behaviours, validated and mapped onto the laws'
frozen gains (`gcs.behaviours.avoidance`): degrees at this edge, radians inside."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from gcs.behaviours.obstacle_tracks import TrackerConfig
from guidance.decision_2d import DecisionConfig
from guidance.decision_3d import PitchGains
from guidance.single_obstacle import (
    SingleObstacleGains,
    SupervisorConfig,
)
from guidance.two_obstacles import TwoObstacleGains
from vision.camera import CameraSpec

_DEFAULTS: Mapping[str, float] = {
    # camera (must match the [vision] table / the aircraft's forward camera)
    "hfov_deg": 60.0, "width_px": 640.0, "height_px": 480.0, "min_area_px": 20.0,
    # obstacles and tiers
    "obstacle_radius_m": 5.0, "engage_range_m": 90.0, "ttc_s": 3.0,
    "sighting_timeout_s": 0.8, "hold_s": 1.5,
    # single obstacle (seed 3.2)
    "k_per_s": 0.6, "edge_bearing_deg": 25.0, "roll_limit_deg": 40.0,
    "clearance_m": 10.0, "safety_margin_m": 8.0, "release_margin_m": 5.0,
    "coast_timeout_s": 2.0, "climb_pitch_deg": 12.0,
    # two obstacles (seed 3.3)
    "k1_per_s": 0.001, "k2_per_s": 0.6, "max_range_difference_m": 50.0,
    "design_airspeed_mps": 20.0, "two_half_fov_deg": 40.0,
    # the narrowest opening across the course (surface to surface) flown between two posts:
    # twice the safety margin and the law's centring error; narrower, each is passed alone
    "pair_gap_m": 20.0,
    # decision layers (seed 3.3.1)
    "safe_distance_m": 70.0, "min_gap_m": 8.0, "path_clearance_m": 10.0, "pseudo_offset_m": 20.0,
    "max_gap_bearing_deg": 28.0, "k3_per_s": 0.8, "max_climb_deg": 12.0, "max_dive_deg": 10.0,
    "vertical_margin_m": 6.0,
    # range from the foot's depression (1: the posts stand on flat ground at the home
    # altitude; 0: an obstacle may stand off the ground, as a deck does), and the attitude's
    # error in that depression
    "foot_range": 1.0, "foot_attitude_std_deg": 0.3,
}


@dataclass(frozen=True)
class AvoidanceGains:
    """The ``[gcs] gains`` of the avoidance behaviours, turned into the laws' frozen gains.

    Building it validates everything: an unknown key, a non-finite value, eta_d outside the
    camera's half view (seed 3.2), k1 breaking 3.22, a pseudo offset not above the minimum
    gap, all raise ValueError naming the gain.
    """

    values: Mapping[str, float]
    spec: CameraSpec = field(init=False)
    supervisor: SupervisorConfig = field(init=False)
    two: TwoObstacleGains = field(init=False)
    plane: DecisionConfig = field(init=False)
    pitch: PitchGains = field(init=False)
    tracker: TrackerConfig = field(init=False)

    def __post_init__(self) -> None:
        unknown = sorted(set(self.values) - set(_DEFAULTS))
        if unknown:
            raise ValueError(f"gcs.gains.{unknown[0]}: unknown avoidance gain (known: "
                             f"{', '.join(sorted(_DEFAULTS))})")
        v = {**_DEFAULTS, **{k: float(x) for k, x in self.values.items()}}
        for key, value in v.items():
            if not math.isfinite(value):
                raise ValueError(f"gcs.gains.{key}: must be finite, got {value}")
        for key in ("width_px", "height_px", "min_area_px"):
            if v[key] != int(v[key]) or v[key] < 1:
                raise ValueError(f"gcs.gains.{key}: must be a positive integer, got {v[key]}")
        object.__setattr__(self, "values", v)

        def build(keys: str, make: Any) -> Any:
            try:
                return make()
            except ValueError as exc:
                raise ValueError(f"gcs.gains ({keys}): {exc}") from None

        spec = build("hfov_deg, width_px, height_px", lambda: CameraSpec(
            int(v["width_px"]), int(v["height_px"]), math.radians(v["hfov_deg"]), 0.0, 0.0))
        half_fov = 0.5 * spec.hfov_rad
        if v["edge_bearing_deg"] >= math.degrees(half_fov):
            raise ValueError(f"gcs.gains.edge_bearing_deg: eta_d = {v['edge_bearing_deg']} deg "
                             f"must lie inside the half view ({math.degrees(half_fov):.1f} deg, "
                             "seed 3.2): the held edge would leave the image")
        single = build("k_per_s, edge_bearing_deg, roll_limit_deg", lambda: SingleObstacleGains(
            k_per_s=v["k_per_s"], edge_bearing_rad=math.radians(v["edge_bearing_deg"]),
            half_fov_rad=half_fov, roll_limit_rad=math.radians(v["roll_limit_deg"])))
        supervisor = build("engage_range_m, clearance_m, ...", lambda: SupervisorConfig(
            gains=single, engage_range_m=v["engage_range_m"], clearance_m=v["clearance_m"],
            safety_margin_m=v["safety_margin_m"], release_margin_m=v["release_margin_m"],
            coast_timeout_s=v["coast_timeout_s"], default_radius_m=v["obstacle_radius_m"],
            climb_pitch_rad=math.radians(v["climb_pitch_deg"])))
        two = build("k1_per_s, k2_per_s, max_range_difference_m, two_half_fov_deg",
                    lambda: TwoObstacleGains(
                        k1_per_s=v["k1_per_s"], k2_per_s=v["k2_per_s"],
                        half_fov_rad=math.radians(v["two_half_fov_deg"]),
                        max_range_difference_m=v["max_range_difference_m"],
                        airspeed_mps=v["design_airspeed_mps"],
                        roll_limit_rad=math.radians(v["roll_limit_deg"])))
        plane = build("safe_distance_m, min_gap_m, ...", lambda: DecisionConfig(
            safe_distance_m=v["safe_distance_m"], min_gap_m=v["min_gap_m"],
            path_clearance_m=v["path_clearance_m"], pseudo_offset_m=v["pseudo_offset_m"],
            max_gap_bearing_rad=math.radians(v["max_gap_bearing_deg"]),
            roll_limit_rad=math.radians(v["roll_limit_deg"])))
        pitch = build("k3_per_s, max_climb_deg, max_dive_deg", lambda: PitchGains(
            k3_per_s=v["k3_per_s"], max_climb_rad=math.radians(v["max_climb_deg"]),
            max_dive_rad=math.radians(v["max_dive_deg"])))
        if v["foot_range"] not in (0.0, 1.0):
            raise ValueError(f"gcs.gains.foot_range: must be 0 or 1, got {v['foot_range']}")
        tracker = build("obstacle_radius_m, foot_attitude_std_deg", lambda: TrackerConfig(
            object_radius_m=v["obstacle_radius_m"], foot_range=v["foot_range"] == 1.0,
            foot_attitude_std_rad=math.radians(v["foot_attitude_std_deg"])))
        for key in ("ttc_s", "sighting_timeout_s", "hold_s", "vertical_margin_m"):
            if v[key] <= 0.0:
                raise ValueError(f"gcs.gains.{key}: must be > 0, got {v[key]}")
        for name, value in (("spec", spec), ("supervisor", supervisor), ("two", two),
                            ("plane", plane), ("pitch", pitch), ("tracker", tracker)):
            object.__setattr__(self, name, value)

    def __getitem__(self, key: str) -> float:
        return self.values[key]


