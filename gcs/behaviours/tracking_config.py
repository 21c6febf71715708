"""The tracking behaviour's configuration (gcs.behaviours.tracking): its gains and their
defaults, and the design check of Theorem 4.3.2 that refuses an unsafe one."""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, replace

from guidance.target_tracking import (
    NuRule,
    TrackingGains,
    TrackingLimits,
)
from guidance.tracking_design import (
    TrackingDesign,
    TrackingVerdict,
    check_tracking_design,
    max_target_speed_mps,
    minimum_standoff_m,
)
from vision.camera import CameraSpec

GAIN_DEFAULTS: dict[str, float] = {
    "k1_per_s": 3.0,  # bearing gain k1 (eq 4.10)
    "theta": 0.5,  # nu bound fraction (eq 4.11)
    "lambda_s": 1.0,  # W2 look-ahead (eq 4.14)
    "discrete_nu": 0.0,  # 1: the discrete nu rule instead of eq 4.14
    "eta_bar_deg": 30.0,  # lateral bearing bound eta_bar (<= half the horizontal view)
    "phi_bar_deg": 20.0,  # roll limit phi_bar
    "standoff_m": -1.0,  # range nu drives towards; < 0: 1.2 x the steady-orbit minimum
    "design_airspeed_mps": 13.0,  # the design point the checker verifies
    "design_wind_mps": 0.0,
    "design_altitude_m": 100.0,
    "design_target_speed_mps": 0.0,
    "camera_hfov_deg": 60.0,  # the side camera the checker assumes ([camera.side])
    "camera_width_px": 640.0,
    "camera_height_px": 480.0,
    "camera_depression_deg": 30.0,
    "view_margin_deg": 3.0,  # kept clear of the top and bottom of the view (roll lag, delay)
    "allow_unsafe": 0.0,  # 1: fly a configuration the checker refuses
    "require_guarantee": 0.0,  # 1: also refuse unless Theorem 4.3.2 holds in full
    "on_command": 0.0,  # 1: wait for an operator command instead of start_s
    "lost_after_s": 1.5,  # no detection this long: target lost
    "acquire_timeout_s": 10.0,  # armed, never seen this long: loiter and search
    "use_wind_message": 1.0,  # 0: always estimate the wind from GPS and airspeed
    "target_altitude_m": 0.0,  # the target's height above home
    "target_window_s": 4.0,  # fixes used for the target's position and velocity
    "target_min_speed_mps": 0.7,  # slower fitted velocities are treated as a still target
    "settle_s": 40.0,  # orbit statistics start this long after capture
    "altitude_kp": 0.015,  # rad / m
    "altitude_ki": 0.002,  # rad / (m s)
    "altitude_kd": 0.03,  # rad / (m / s)
    "pitch_limit_deg": 25.0,  # the vehicle's PTCH_LIM_* clamp it further
}
_BOOLEAN_GAINS = ("discrete_nu", "allow_unsafe", "require_guarantee", "on_command",
                  "use_wind_message")


class UnsafeTrackingConfig(ValueError):
    """The design checker refused the configuration; the message names the constraint."""



# -- configuration --------------------------------------------------------------------------


@functools.lru_cache(maxsize=64)
def _steady_minimum_standoff_m(gains: TrackingGains, limits: TrackingLimits,
                               airspeed_mps: float, wind_mps: float) -> float | None:
    """`minimum_standoff_m` of the settled orbit (a pure function of frozen inputs, and a
    scan of a thousand checks: memoised, so a sweep or a restart pays for it once)."""
    return minimum_standoff_m(gains, limits, airspeed_mps, wind_mps, steady_orbit_only=True)


@dataclass(frozen=True)
class TrackingDesignSummary:
    """What the configuration check concluded: the standoff used, the steady-orbit verdict
    (decides), the full Theorem 4.3.2 verdict (reported) and the moving-target bound."""

    standoff_m: float
    steady: TrackingVerdict
    full: TrackingVerdict
    max_target_speed_mps: float
    refusals: tuple[str, ...]

    def as_dict(self) -> dict[str, object]:
        return {
            "standoff_m": self.standoff_m,
            "steady_orbit_ok": self.steady.in_view_guaranteed,
            "in_view_guaranteed": self.full.in_view_guaranteed,
            "theorem_failed_constraints": list(self.full.reasons),
            "circular_orbit_possible": self.full.circular_orbit_possible,
            "max_target_speed_mps": self.max_target_speed_mps,
            "refusals": list(self.refusals),
        }


@dataclass(frozen=True)
class TrackingBehaviourConfig:
    """The behaviour's settings, from ``[gcs]`` (see `GAIN_DEFAULTS`)."""

    gains: TrackingGains
    limits: TrackingLimits
    camera: CameraSpec
    design_airspeed_mps: float
    design_wind_mps: float
    design_target_speed_mps: float
    start_s: float
    values: dict[str, float]

    @classmethod
    def from_gains(cls, raw: dict[str, float], start_s: float = 0.0) -> TrackingBehaviourConfig:
        unknown = sorted(set(raw) - set(GAIN_DEFAULTS))
        if unknown:
            raise ValueError(f"gcs.gains.{unknown[0]}: unknown gain for track_target "
                             f"(known: {', '.join(sorted(GAIN_DEFAULTS))})")
        v = {**GAIN_DEFAULTS, **{k: float(x) for k, x in raw.items()}}
        for key, value in v.items():
            if not math.isfinite(value):
                raise ValueError(f"gcs.gains.{key}: must be finite, got {value}")
        for key in _BOOLEAN_GAINS:
            if v[key] not in (0.0, 1.0):
                raise ValueError(f"gcs.gains.{key}: must be 0 or 1, got {v[key]:g}")
        for key in ("design_airspeed_mps", "design_altitude_m", "lost_after_s",
                    "target_window_s", "settle_s", "pitch_limit_deg", "camera_hfov_deg"):
            if not v[key] > 0.0:
                raise ValueError(f"gcs.gains.{key}: must be > 0, got {v[key]:g}")
        for key in ("design_wind_mps", "design_target_speed_mps", "acquire_timeout_s",
                    "altitude_kp", "altitude_ki", "altitude_kd", "target_min_speed_mps"):
            if v[key] < 0.0:
                raise ValueError(f"gcs.gains.{key}: must be >= 0, got {v[key]:g}")
        if v["pitch_limit_deg"] >= 45.0:
            raise ValueError(f"gcs.gains.pitch_limit_deg: must be < 45, got "
                             f"{v['pitch_limit_deg']:g}")
        try:
            camera = CameraSpec(int(v["camera_width_px"]), int(v["camera_height_px"]),
                                math.radians(v["camera_hfov_deg"]), 0.5 * math.pi,
                                math.radians(v["camera_depression_deg"]))
            gains = TrackingGains(
                k1_per_s=v["k1_per_s"], theta=v["theta"], lambda_s=v["lambda_s"],
                rule=NuRule.DISCRETE if v["discrete_nu"] else NuRule.CONTINUOUS,
                standoff_m=max(v["standoff_m"], 0.0))
            limits = TrackingLimits.from_camera(
                camera, math.radians(v["eta_bar_deg"]), math.radians(v["phi_bar_deg"]),
                v["design_altitude_m"])
            margin = math.radians(v["view_margin_deg"])
            if not 0.0 <= margin < limits.vertical_half_fov_rad:
                raise ValueError(f"gcs.gains.view_margin_deg: must lie in [0, "
                                 f"{math.degrees(limits.vertical_half_fov_rad):.1f}) deg (half "
                                 f"the vertical view), got {v['view_margin_deg']:g}")
            limits = replace(limits,
                             vertical_half_fov_rad=limits.vertical_half_fov_rad - margin)
        except ValueError as exc:
            raise ValueError(f"track_target: {exc}") from None
        return cls(gains, limits, camera, v["design_airspeed_mps"], v["design_wind_mps"],
                   v["design_target_speed_mps"], start_s, v)

    def flag(self, key: str) -> bool:
        return self.values[key] == 1.0

    def design(self) -> TrackingDesignSummary:
        """Run the design checker (module docstring); the standoff it settles on."""
        va, vw = self.design_airspeed_mps, self.design_wind_mps
        refusals: list[str] = []
        if vw >= va:
            refusals.append(f"wind below airspeed: design wind {vw:g} m/s >= airspeed "
                            f"{va:g} m/s, no orbit exists (Theorem 4.3.3)")
        standoff = self.values["standoff_m"]
        if standoff < 0.0:
            found = _steady_minimum_standoff_m(self.gains, self.limits, va,
                                               min(vw, 0.999 * va))
            if found is None:
                refusals.append("steady orbit: no range up to 100 km lets the settled orbit "
                                "keep the target in the vertical view within the roll limit "
                                "(eq 4.18-4.23 with eta_bar = 0)")
                standoff = 10.0 * self.limits.altitude_m
            else:
                # The middle (geometric) of the eta = 0 orbit's range band through `found`:
                # nu drives the mean range there, so the orbit swings about it both ways.
                standoff = found * math.sqrt(
                    (va + min(vw, 0.999 * va)) / (va - min(vw, 0.999 * va)))
        elif standoff == 0.0:
            standoff = self.limits.altitude_m  # the seed's "minimise rho": check at rho = h
        # The band is the eta = 0 orbit of Theorem 4.3.3 centred (geometrically) on the
        # standoff: rho (Va + Vw cos) is constant along it, so rho_max / rho_min = ratio.
        vw_c = min(vw, 0.999 * va)
        ratio = (va + vw_c) / (va - vw_c)
        rho_min, rho_max = standoff / math.sqrt(ratio), standoff * math.sqrt(ratio)
        steady = check_tracking_design(TrackingDesign(
            gains=self.gains, limits=replace(self.limits, bearing_limit_rad=0.0),
            airspeed_mps=va, wind_speed_mps=vw_c, rho_min_m=rho_min, rho_max_m=rho_max))
        full_design = TrackingDesign(
            gains=self.gains, limits=self.limits, airspeed_mps=va, wind_speed_mps=vw_c,
            rho_min_m=rho_min, rho_max_m=rho_max, target_speed_mps=self.design_target_speed_mps)
        full = check_tracking_design(full_design)
        speed_bound = max_target_speed_mps(full_design)
        if not steady.in_view_guaranteed:
            refusals.extend(f"steady orbit {r}" for r in steady.reasons
                            if not r.startswith("wind below airspeed"))
        if self.design_target_speed_mps > 0.0 and self.design_target_speed_mps >= speed_bound:
            refusals.append(f"target speed: {self.design_target_speed_mps:g} m/s is not below "
                            f"the bound {speed_bound:.2f} m/s = min(k1 (1 - theta) eta_bar "
                            f"rho_min, Va - Vw)")
        if self.flag("require_guarantee") and not full.in_view_guaranteed:
            refusals.extend(f"Theorem 4.3.2 {r}" for r in full.reasons)
        return TrackingDesignSummary(standoff, steady, full, speed_bound, tuple(refusals))
