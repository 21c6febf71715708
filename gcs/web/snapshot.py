"""The web view's state of one vehicle, read from the daemon's objects with no I/O: what
``GET /api/vehicles`` returns and the WebSocket pushes (docs/web.md lists the fields).

Positions are in a local north-east frame: the harness's origin when it gives a `WebScene`
(`gcs fly`: the SITL's own frame, so the true obstacles line up), otherwise the first position
the vehicle reported. Angles are radians, distances metres, times the vehicle's clock.

An estimate's position is the aircraft's plus its range along the line of sight (heading +
camera azimuth + bearing); its 2-sigma ellipse is the range/bearing covariance carried to north
and east to first order (`covariance_ne`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from gcs.behaviours.obstacle_tracks import ObstacleTracker
from gcs.link_health import vehicle_safety
from gcs.setpoints import CommandState
from vision.frames import euler_from_quaternion
from vision.geodesy import GeodeticOrigin, ned_from_geodetic

if TYPE_CHECKING:
    from gcs.daemon_control import DaemonControl
    from gcs.vehicle_session import VehicleSession

ELLIPSE_SIGMAS = 2.0
"""The uncertainty ellipses are drawn at 2 sigma (86 % of a 2-D Gaussian's mass)."""


@dataclass(frozen=True)
class SceneObstacle:
    """A true obstacle, as the harness knows it: a cylinder (radius_m) or a box (length_m
    along yaw_rad, width_m across), standing from base_m to base_m + height_m."""

    north_m: float
    east_m: float
    shape: str = "cylinder"
    radius_m: float = 0.0
    length_m: float = 0.0
    width_m: float = 0.0
    yaw_rad: float = 0.0
    base_m: float = 0.0
    height_m: float = 0.0


@dataclass(frozen=True)
class WebScene:
    """What a harness knows and the daemon does not: the local frame's origin (degrees),
    the mission's waypoints (north, east, altitude) and the true obstacles."""

    origin_lat_deg: float
    origin_lon_deg: float
    waypoints: tuple[tuple[float, float, float], ...] = ()
    obstacles: tuple[SceneObstacle, ...] = field(default_factory=tuple)

    @classmethod
    def from_scenario(cls, scenario: Any, origin_lat_deg: float,
                      origin_lon_deg: float) -> WebScene:
        """The scene of a scenario (its ``waypoints`` and ``obstacles`` entries, read by
        attribute: this package never imports the simulator) around the SITL's origin."""
        waypoints = tuple((float(w.north_m), float(w.east_m), float(w.altitude_m))
                          for w in getattr(scenario, "waypoints", ()))
        obstacles = tuple(SceneObstacle(
            float(o.north_m), float(o.east_m), str(o.shape), float(o.radius_m),
            float(o.length_m), float(o.width_m), math.radians(float(o.yaw_deg)),
            float(o.base_m), float(o.height_m)) for o in getattr(scenario, "obstacles", ()))
        return cls(origin_lat_deg, origin_lon_deg, waypoints, obstacles)

    def clearance_m(self, north_m: float, east_m: float) -> float | None:
        """Horizontal distance from (north, east) to the nearest obstacle's surface (negative
        inside one; None without obstacles)."""
        best: float | None = None
        for o in self.obstacles:
            dn, de = north_m - o.north_m, east_m - o.east_m
            if o.shape == "box":
                # In the box's own axes: length along yaw, width across.
                c, s = math.cos(o.yaw_rad), math.sin(o.yaw_rad)
                along, across = dn * c + de * s, -dn * s + de * c
                qa, qc = abs(along) - o.length_m / 2, abs(across) - o.width_m / 2
                outside = math.hypot(max(qa, 0.0), max(qc, 0.0))
                d = outside if outside > 0.0 else max(qa, qc)
            else:
                d = math.hypot(dn, de) - o.radius_m
            best = d if best is None else min(best, d)
        return best

    def as_json(self) -> dict[str, Any]:
        return {"origin_lat_deg": self.origin_lat_deg, "origin_lon_deg": self.origin_lon_deg,
                "waypoints": [{"north_m": n, "east_m": e, "alt_m": a}
                              for n, e, a in self.waypoints],
                "obstacles": [dataclasses.asdict(o) for o in self.obstacles]}


def covariance_ne(range_m: float, los_rad: float, cov_rb: np.ndarray) -> np.ndarray:
    """The north-east covariance of the point at `range_m` along azimuth `los_rad`, given the
    (range, bearing) covariance `cov_rb`: J C Jᵀ with J = ∂(r cos θ, r sin θ)/∂(r, θ), the
    first-order propagation of a polar estimate."""
    c, s = math.cos(los_rad), math.sin(los_rad)
    jac = np.array([[c, -range_m * s], [s, range_m * c]])
    out: np.ndarray = jac @ np.asarray(cov_rb, dtype=float) @ jac.T
    return out


def ellipse(cov_ne: np.ndarray, sigmas: float = ELLIPSE_SIGMAS) -> dict[str, float]:
    """The `sigmas` ellipse of a 2x2 north-east covariance: semi-axes (m) and the major
    axis's azimuth (rad from north towards east), from its eigendecomposition."""
    sym = 0.5 * (np.asarray(cov_ne, dtype=float) + np.asarray(cov_ne, dtype=float).T)
    values, vectors = np.linalg.eigh(sym)
    minor, major = (sigmas * math.sqrt(max(float(v), 0.0)) for v in values)
    north, east = vectors[0, 1], vectors[1, 1]
    return {"major_m": major, "minor_m": minor,
            "azimuth_rad": math.atan2(float(east), float(north))}


def time_to_collision_s(range_m: float, look_rad: float, speed_mps: float) -> float | None:
    """range / closing speed for a still object at `look_rad` off the velocity (None when
    it is not closing)."""
    closing = speed_mps * math.cos(look_rad)
    return range_m / closing if closing > 0.1 else None


class LocalFrame:
    """Geodetic -> local north/east, with the origin fixed at the first fix (or the scene's)."""

    def __init__(self, scene: WebScene | None = None) -> None:
        self.origin: GeodeticOrigin | None = (
            None if scene is None else
            GeodeticOrigin.from_degrees(scene.origin_lat_deg, scene.origin_lon_deg, 0.0))

    def anchor(self, lat_deg: float, lon_deg: float) -> GeodeticOrigin:
        """The origin, set at this fix when there is none yet."""
        if self.origin is None:
            self.origin = GeodeticOrigin.from_degrees(lat_deg, lon_deg, 0.0)
        return self.origin

    def north_east(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        """A point in the frame; the first point converted anchors it (`anchor`)."""
        origin = self.anchor(lat_deg, lon_deg)
        north, east, _ = ned_from_geodetic(origin, math.radians(lat_deg), math.radians(lon_deg),
                                           0.0)
        return north, east

    def origin_deg(self) -> tuple[float, float] | None:
        if self.origin is None:
            return None
        return math.degrees(self.origin.lat_rad), math.degrees(self.origin.lon_rad)


def _finite(value: float | None, digits: int = 4) -> float | None:
    if value is None or not math.isfinite(value):
        return None
    return round(float(value), digits)


def _estimate(source: str, ident: int, range_m: float, bearing_rad: float, look_rad: float,
              cov_rb: np.ndarray, own: tuple[float, float, float, float] | None,
              extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """One tracked object; `own` = (north, east, yaw, groundspeed) of the aircraft."""
    out: dict[str, Any] = {"source": source, "id": ident, "range_m": _finite(range_m, 2),
                           "bearing_rad": _finite(bearing_rad),
                           "range_std_m": _finite(math.sqrt(max(cov_rb[0, 0], 0.0)), 2),
                           "bearing_std_rad": _finite(math.sqrt(max(cov_rb[1, 1], 0.0)), 5),
                           "covariance_rb": [[_finite(float(v), 6) for v in row]
                                             for row in cov_rb],
                           "north_m": None, "east_m": None, "covariance_ne": None,
                           "ellipse": None, "ttc_s": None}
    if own is not None:
        north, east, yaw, speed = own
        los = yaw + look_rad
        cov = covariance_ne(range_m, los, cov_rb)
        out.update(north_m=_finite(north + range_m * math.cos(los), 2),
                   east_m=_finite(east + range_m * math.sin(los), 2),
                   covariance_ne=[[_finite(float(v), 4) for v in row] for row in cov],
                   ellipse={k: _finite(v, 4) for k, v in ellipse(cov).items()},
                   ttc_s=_finite(time_to_collision_s(range_m, look_rad, speed), 2))
    out.update(extra or {})
    return out


def estimates(session: VehicleSession,
              own: tuple[float, float, float, float] | None) -> list[dict[str, Any]]:
    """The pipeline's OOSM-EKF estimate and the behaviour's obstacle tracks (if it has a
    tracker), each with range, bearing, local position, covariance and time to collision."""
    pipeline = session.pipeline
    out: list[dict[str, Any]] = []
    est = pipeline.estimator.estimate()
    azimuth = math.radians(pipeline.config.vision.azimuth_deg)
    if est is not None:
        out.append(_estimate("ekf", int(est.object_index), est.range_m, est.bearing_rad,
                             azimuth + est.bearing_rad, np.asarray(est.covariance), own,
                             {"time_s": _finite(est.time_s, 3)}))
    tracker = getattr(session.behaviour, "tracker", None)
    if isinstance(tracker, ObstacleTracker):
        covs = tracker.track_covariances()
        for t in tracker.tracks():
            cov = covs.get(int(t.track_id), np.diag([t.range_std_m**2, 0.0]))
            out.append(_estimate("track", int(t.track_id), t.range_m, t.bearing_rad,
                                 t.bearing_rad, cov, own,
                                 {"time_s": _finite(t.time_s, 3),
                                  "radius_m": _finite(t.radius_m, 2),
                                  "last_seen_s": _finite(t.last_seen_s, 3)}))
    return out


def behaviour_reason(behaviour: object) -> str:
    """Why the behaviour does what it does now: its ``reason`` when it keeps one (the vision
    avoidance and scanning behaviours), else ''."""
    reason = getattr(behaviour, "reason", "")
    return reason if isinstance(reason, str) else ""


def setpoint_json(msg: Any) -> dict[str, Any] | None:
    """A SET_ATTITUDE_TARGET as roll / pitch / yaw (rad) and its time (s, vehicle clock)."""
    if msg is None:
        return None
    roll, pitch, yaw = euler_from_quaternion(np.asarray(msg.q, dtype=float))
    return {"roll_rad": _finite(float(roll)), "pitch_rad": _finite(float(pitch)),
            "yaw_rad": _finite(float(yaw)), "time_s": _finite(msg.time_boot_ms / 1000.0, 3),
            "thrust": _finite(float(msg.thrust), 3)}


def vehicle_state(daemon: DaemonControl, session: VehicleSession, frame: LocalFrame, now_s: float,
                  last_setpoint: Any = None,
                  cameras: Iterable[int] = ()) -> dict[str, Any]:
    """The JSON object of one vehicle (docs/web.md, ``GET /api/vehicles``); `now_s` is the
    links' clock (time.monotonic), for the link's silence."""
    pipeline = session.pipeline
    tel = pipeline.telemetry.snapshot()
    hb, att, pos, air = tel.heartbeat, tel.attitude, tel.position, tel.air_data
    own: tuple[float, float, float, float] | None = None
    north = east = None
    if pos is not None and att is not None:
        north, east = frame.north_east(pos.latitude_deg, pos.longitude_deg)
        vn, ve, _ = pos.velocity_ned_mps
        speed = math.hypot(vn, ve) if air is None else air.airspeed_mps
        own = (north, east, att.yaw_rad, speed)
    vehicle = daemon.vehicle_link(session.system_id)
    link: dict[str, Any] = {"connected": vehicle is not None}
    if vehicle is not None:
        link.update(alive=bool(vehicle.alive), last_heard_s=_finite(now_s - vehicle.last_rx_s, 3),
                    messages=vehicle.counters.messages,
                    sequence_gaps=vehicle.counters.sequence_gaps,
                    lost_events=vehicle.counters.lost_events)
    link["refusals"] = daemon.refusals()
    rx = pipeline.receiver.stats
    state = pipeline.modes.state
    return {
        "system_id": session.system_id,
        "vehicle_time_s": _finite(pipeline.vehicle_time_s, 3),
        "mode": tel.mode_name,
        "armed": None if hb is None else bool(hb.base_mode & 128),
        "lat": None if pos is None else pos.latitude_deg,
        "lon": None if pos is None else pos.longitude_deg,
        "alt_m": None if pos is None else _finite(pos.relative_altitude_m, 2),
        "north_m": _finite(north, 2), "east_m": _finite(east, 2),
        "airspeed_mps": None if air is None else _finite(air.airspeed_mps, 2),
        "groundspeed_mps": None if air is None else _finite(air.groundspeed_mps, 2),
        "roll_rad": None if att is None else _finite(att.roll_rad),
        "pitch_rad": None if att is None else _finite(att.pitch_rad),
        "yaw_rad": None if att is None else _finite(att.yaw_rad),
        "behaviour": session.behaviour.name,
        "reason": behaviour_reason(session.behaviour),
        "in_command": state is CommandState.IN_COMMAND,
        "command_state": str(state),
        "operator_hold": bool(pipeline.operator_hold),
        "last_setpoint": setpoint_json(last_setpoint),
        "setpoints_sent": pipeline.stats.setpoints_sent,
        "estimates": estimates(session, own),
        "cameras": sorted(cameras),
        "frames_received": pipeline.stats.frames_received,
        "frames_dropped": (pipeline.stats.frames_stale + pipeline.stats.frames_future
                           + rx.frames_dropped + rx.handshakes_refused),
        "link": link,
        "safety": vehicle_safety(session),
    }
