""""laser_reactive" (seed 2.1.2; gcs.behaviours.laser_avoidance): laser returns become a
reactive detour uploaded as a mission."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from gcs.behaviours.interface import DistanceObservation
from gcs.behaviours.laser_mission import (
    WIND_SIZING_GAINS,
    LaserMissionBehaviour,
    PolylineTrack,
    Pose2,
    checked_gains,
    distance_to_polyline_m,
    wind_sizing,
)
from gcs.config_schema import GcsConfig
from guidance.laser_reactive import (
    LocatedReturn,
    ReactiveConfig,
    ReturnStatus,
    plan_reactive,
)
from guidance.wind_turns import WindTurnSizing

_REACTIVE_GAINS = {"turn_radius_m": 30.0, "z_l_m": 90.0, "z_w_m": 55.0,
                   "replan_clearance_m": 10.0, "approach_angle_deg": 60.0,
                   "path_gain_per_m": 0.02, **WIND_SIZING_GAINS}


class LaserReactiveBehaviour(LaserMissionBehaviour):
    """"laser_reactive": seed 2.1.2 waypoints around laser-detected obstacles (module doc)."""

    name = "laser_reactive"

    def __init__(self, config: ReactiveConfig, replan_clearance_m: float,
                 sizing: WindTurnSizing | None = None) -> None:
        super().__init__()
        self.sizing = sizing if sizing is not None else WindTurnSizing(
            config.turn_radius_m, math.radians(WIND_SIZING_GAINS["roll_limit_deg"]),
            WIND_SIZING_GAINS["wind_radius_margin"])
        self._plan_radius_m = config.turn_radius_m
        if not (math.isfinite(replan_clearance_m) and replan_clearance_m > 0.0):
            raise ValueError(f"replan_clearance_m must be > 0, got {replan_clearance_m!r}")
        self.config = config
        self.replan_clearance_m = replan_clearance_m
        self._plan_track: PolylineTrack | None = None
        self._plan_resume_along_m = 0.0
        self._plan_leg = 0
        self._plan_points = 0
        self.avoidances = 0
        self.rejoined = 0

    @classmethod
    def from_config(cls, config: GcsConfig) -> LaserReactiveBehaviour:
        """From [gcs] gains turn_radius_m, z_l_m, z_w_m (Theorem 2.1.1: z_l >= 3R),
        replan_clearance_m, approach_angle_deg, path_gain_per_m, roll_limit_deg and
        wind_radius_margin (`wind_sizing`)."""
        if config.steps:
            raise ValueError("behaviour 'laser_reactive' takes no steps")
        g = checked_gains(config.gains, _REACTIVE_GAINS, cls.name)
        reactive = ReactiveConfig(g["turn_radius_m"], g["z_l_m"], g["z_w_m"],
                                  math.radians(g["approach_angle_deg"]), g["path_gain_per_m"])
        return cls(reactive, g["replan_clearance_m"], wind_sizing(g, cls.name))

    def on_reading(self, obs: DistanceObservation, pose: Pose2,
                   located: LocatedReturn | None) -> None:
        track = self._original_track
        assert track is not None and self.memory is not None
        leg = track.segment
        if self._plan_track is not None:
            self._plan_track.advance(pose.ne)
            if leg > self._plan_leg or (leg == self._plan_leg
                                        and track.along_m(pose.ne) >= self._plan_resume_along_m):
                self._plan_track = None
                self.rejoined += 1
                self.event("rejoined", f"back on original leg {leg}")
        if located is None or located.status is not ReturnStatus.ACCEPTED:
            return
        radius = self.planning_radius_m()
        assert self.sizing is not None
        if self._plan_track is not None and not self._threatened(pose) \
                and not self.sizing.changed(self._plan_radius_m, radius):
            return
        w1, w2 = self.original_ne[leg], self.original_ne[leg + 1]
        config = self.config_for(radius)
        plan = plan_reactive(pose.ne, pose.course_rad, w1, w2, self.memory.points_ne(),
                             config)
        if plan is None:
            self.counters["no_trackable_side"] = self.counters.get("no_trackable_side", 0) + 1
            return
        rest = self.original_ne[leg + 2:]
        points = np.vstack([np.array(plan.waypoints_ne), rest]) if rest.size else \
            np.array(plan.waypoints_ne)
        self._plan_track = PolylineTrack(np.vstack([pose.ne[None, :], points]))
        self._plan_leg = leg
        resume = np.array(plan.waypoints_ne[-2]) if len(plan.waypoints_ne) >= 3 else w2
        self._plan_resume_along_m = float((resume - w1) @ (w2 - w1)) / max(
            float(np.hypot(*(w2 - w1))), 1e-9)
        self._plan_points = self.counters["obstacle_points"]
        self._plan_radius_m = radius
        self.avoidances += 1
        side = "left" if plan.side.side < 0 else "right"
        self.queue_mission(points, self.original_alt_m[leg + 1],
                           f"reactive {side} side, tracking case {plan.estimate.case.value}")

    def config_for(self, radius_m: float) -> ReactiveConfig:
        """The configuration with the turn radius sized for the wind: R, and z_l kept at
        least 3R (Theorem 2.1.1: the worst-case turn, 180 deg then 90 deg, needs 3R of
        travel before the obstacle). z_w stands: it is the obstacle's width allowance."""
        if radius_m <= self.config.turn_radius_m:
            return self.config
        return dataclasses.replace(self.config, turn_radius_m=radius_m,
                                   z_l_m=max(self.config.z_l_m, 3.0 * radius_m))

    def _threatened(self, pose: Pose2) -> bool:
        """Does a point seen since the plan lie within replan_clearance_m of its rest?"""
        assert self.memory is not None and self._plan_track is not None
        new = self.counters["obstacle_points"] - self._plan_points
        if new <= 0:
            return False
        pts = self.memory.points_ne()[-new:]
        rest = self._plan_track.remaining(pose.ne)
        return bool(np.any(distance_to_polyline_m(pts, rest) < self.replan_clearance_m))

    def extra_fields(self) -> dict[str, object]:
        return {"avoidances": self.avoidances, "rejoined_original_path": self.rejoined,
                "reactive_config": {"turn_radius_m": self.config.turn_radius_m,
                                    "z_l_m": self.config.z_l_m, "z_w_m": self.config.z_w_m},
                "last_plan_radius_m": self._plan_radius_m}
