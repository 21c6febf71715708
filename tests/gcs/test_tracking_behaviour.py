"""The "track_target" behaviour: geometry, design refusal, fallbacks, never a NaN setpoint,
the closed loop in process, and the SITL flights with `gcs fly` as a subprocess."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from collections import deque
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flighttest.scenario import load_flight_scenario
from gcs.behaviours import BehaviourInputs, FrameObservation, create_behaviour, tracking
from gcs.behaviours.tracking import TrackingBehaviour
from gcs.behaviours.tracking_config import (
    GAIN_DEFAULTS,
    TrackingBehaviourConfig,
    UnsafeTrackingConfig,
)
from gcs.behaviours.tracking_geometry import (
    TargetTrack,
    WindEstimator,
    ground_point_ne,
    relative_geometry,
)
from gcs.config_schema import GcsConfig, GcsStepConfig
from gcs.link import AttitudeLimits
from gcs.vehicle_state import AirDataSample, AttitudeSample, PositionSample, Telemetry, WindSample
from guidance.target_tracking import search_roll_rad
from guidance.tracking_kinematics import GRAVITY_MPS2, WindNE
from vision.camera import CameraSpec, project_points_ned
from vision.geodesy import GeodeticOrigin, geodetic_from_ned, ned_from_geodetic
from vision.messages import Blob

ROOT = Path(__file__).resolve().parents[2]
SIDE = CameraSpec(480, 360, math.radians(60.0), 0.5 * math.pi, math.radians(30.0))
ORIGIN = GeodeticOrigin.from_degrees(-35.363261, 149.165230, 584.0)
LIMITS = AttitudeLimits(math.radians(45.0), math.radians(20.0), math.radians(-25.0))
SIDE_GAINS = {"camera_width_px": 480.0, "camera_height_px": 360.0}


def behaviour(**gains: float) -> TrackingBehaviour:
    return TrackingBehaviour(TrackingBehaviourConfig.from_gains({**SIDE_GAINS, **gains}))


# -- geometry --------------------------------------------------------------------------------


@settings(max_examples=60, deadline=None)
@given(st.floats(-0.3, 0.3), st.floats(-0.15, 0.15), st.floats(-math.pi, math.pi),
       st.floats(40.0, 250.0), st.floats(-0.4, 0.4), st.floats(60.0, 200.0))
def test_ground_point_inverts_the_camera_projection(roll: float, pitch: float, yaw: float,
                                                    rng_m: float, eta: float,
                                                    height: float) -> None:
    los = yaw + 0.5 * math.pi + eta
    target = np.array([[rng_m * math.cos(los), rng_m * math.sin(los), 0.0]])
    uv, depth = project_points_ned(SIDE, target, np.array([0.0, 0.0, -height]), roll, pitch,
                                   yaw)
    if not depth[0] > 0.0:
        return
    point = ground_point_ne(SIDE, float(uv[0, 0]), float(uv[0, 1]), roll, pitch, yaw,
                            (0.0, 0.0), height)
    assert point is not None
    assert point == pytest.approx((target[0, 0], target[0, 1]), abs=1e-6 * rng_m)


def test_ground_point_above_the_horizon_is_none_and_bad_height_refused() -> None:
    # A right-wing camera rolled 60 deg left looks 30 deg above the horizon.
    assert ground_point_ne(SIDE, 240.0, 180.0, math.radians(-60.0), 0.0, 0.0, (0.0, 0.0),
                           100.0) is None
    with pytest.raises(ValueError, match="height"):
        ground_point_ne(SIDE, 240.0, 180.0, 0.0, 0.0, 0.0, (0.0, 0.0), 0.0)


def test_relative_bearing_positive_aft_of_the_right_wing_like_the_image() -> None:
    # Heading north: the right wing points east; a point south-east is aft of it.
    rho, eta = relative_geometry((0.0, 0.0), 0.0, (0.0, 100.0))
    assert rho == pytest.approx(100.0) and eta == pytest.approx(0.0, abs=1e-12)
    _, eta_aft = relative_geometry((0.0, 0.0), 0.0, (-20.0, 100.0))
    assert eta_aft > 0.0
    uv, _ = project_points_ned(SIDE, np.array([[-20.0, 100.0, 0.0]]),
                               np.array([0.0, 0.0, -100.0]), 0.0, 0.0, 0.0)
    assert uv[0, 0] > SIDE.principal_point_px[0]  # house rule: positive = right in the image


def test_target_track_recovers_a_constant_velocity_and_averages_a_still_target() -> None:
    rng = np.random.default_rng(4)
    moving = TargetTrack(window_s=4.0, min_speed_mps=0.7)
    still = TargetTrack(window_s=4.0, min_speed_mps=0.7)
    for k in range(60):
        t = 0.1 * k
        noise = rng.normal(0.0, 0.5, 2)
        moving.add(t, 10.0 + 3.0 * t + noise[0], -5.0 - 2.0 * t + noise[1])
        still.add(t, 10.0 + noise[0], -5.0 + noise[1])
    (n, e), v = moving.estimate(6.5)
    assert (v.north_mps, v.east_mps) == pytest.approx((3.0, -2.0), abs=0.3)
    assert (n, e) == pytest.approx((10.0 + 19.5, -5.0 - 13.0), abs=1.0)
    (n, e), v = still.estimate(100.0)
    assert v.speed_mps == 0.0
    assert (n, e) == pytest.approx((10.0, -5.0), abs=0.4)
    with pytest.raises(ValueError, match="no target fix"):
        TargetTrack(4.0, 0.7).estimate(0.0)


def test_wind_from_gps_over_a_turn_matches_the_true_wind() -> None:
    wind = WindNE.from_meteorological(5.0, 0.0)
    est = WindEstimator()
    for k in range(200):
        heading = 0.05 * k
        vn = 13.0 * math.cos(heading) + wind.north_mps
        ve = 13.0 * math.sin(heading) + wind.east_mps
        est.add(0.1 * k, vn, ve, 13.0)
    w = est.estimate(heading_rad=0.0)  # a wrong heading: the turn fit does not use it
    assert est.source == "gps_turn"
    assert (w.north_mps, w.east_mps) == pytest.approx((-5.0, 0.0), abs=1e-6)


# -- configuration -----------------------------------------------------------------------------


def test_seed_configurations_are_accepted_with_a_feasible_standoff() -> None:
    for eta_bar in (0.0, 30.0):
        for phi_bar in (20.0, 30.0):
            b = behaviour(eta_bar_deg=eta_bar, phi_bar_deg=phi_bar, design_wind_mps=5.0)
            assert b.design.steady.in_view_guaranteed
            assert b.design.refusals == ()
            assert 20.0 < b.gains.standoff_m < 500.0


def test_wind_stronger_than_the_airspeed_is_refused_unless_allowed() -> None:
    with pytest.raises(UnsafeTrackingConfig, match="wind below airspeed"):
        behaviour(design_wind_mps=14.0)
    assert behaviour(design_wind_mps=14.0, allow_unsafe=1.0).design.refusals


def test_impossible_roll_limit_for_the_view_is_refused_naming_the_constraint() -> None:
    # Camera 60 deg down: seeing the target within a 5 deg roll needs a range at which the
    # orbit needs more roll than that.
    with pytest.raises(UnsafeTrackingConfig, match="steady orbit"):
        behaviour(camera_depression_deg=60.0, phi_bar_deg=5.0)


def test_bearing_bound_wider_than_the_view_is_refused() -> None:
    with pytest.raises(ValueError, match="half horizontal field of view"):
        behaviour(eta_bar_deg=35.0)


def test_target_faster_than_the_bound_is_refused() -> None:
    b = behaviour(design_wind_mps=5.0)
    bound = b.design.max_target_speed_mps
    with pytest.raises(UnsafeTrackingConfig, match="target speed"):
        behaviour(design_wind_mps=5.0, design_target_speed_mps=bound + 0.5)
    assert behaviour(design_wind_mps=5.0, design_target_speed_mps=0.5 * bound)


def test_require_guarantee_names_the_failing_theorem_constraint() -> None:
    with pytest.raises(UnsafeTrackingConfig, match=r"Theorem 4\.3\.2 eq 4\.2"):
        behaviour(design_wind_mps=5.0, require_guarantee=1.0)


def test_bad_gains_are_refused_by_name() -> None:
    with pytest.raises(ValueError, match=r"gcs\.gains\.k_1"):
        behaviour(k_1=3.0)
    with pytest.raises(ValueError, match=r"gcs\.gains\.allow_unsafe"):
        behaviour(allow_unsafe=0.5)
    with pytest.raises(ValueError, match="view_margin_deg"):
        behaviour(view_margin_deg=40.0)
    with pytest.raises(ValueError, match="steps"):
        TrackingBehaviour.from_config(GcsConfig(behaviour="track_target",
                                                steps=[GcsStepConfig(hold_s=1.0)]))


def test_registry_builds_the_behaviour_from_the_examples() -> None:
    for name in ("track_calm", "track_wind", "track_moving", "track_wind_6dof"):
        scenario = load_flight_scenario(ROOT / "examples" / f"{name}.toml")
        assert scenario.gcs is not None
        b = create_behaviour(scenario.gcs)
        assert b.name == "track_target"


# -- closed loop in process --------------------------------------------------------------------


@dataclass
class _Plane:
    """Coordinated-turn kinematics with a first-order roll (the seed's eq 4.1-4.5).

    With ``alpha`` > 0 it flies at that angle of attack, so its body yaw is not its heading
    (the air velocity's): in a bank the yaw leads by ``alpha sin(phi)``, reached through the
    yaw mode (time constant ``yaw_lag_s``) after a roll, as a real airframe's does."""

    north: float
    east: float
    heading: float
    roll: float
    airspeed: float
    wind: WindNE
    alpha: float = 0.0
    yaw_lag_s: float = 0.7
    yaw_lead: float = 0.0

    @property
    def yaw(self) -> float:
        return self.heading + self.yaw_lead

    @property
    def pitch(self) -> float:
        """Level flight: ``tan(theta) = tan(alpha) cos(phi)``."""
        return math.atan(math.tan(self.alpha) * math.cos(self.roll))

    def step(self, roll_cmd: float, dt: float) -> None:
        self.roll += (roll_cmd - self.roll) * min(1.0, 8.0 * dt)
        a, p = self.alpha, self.pitch
        steady = math.atan2(math.sin(a) * math.sin(self.roll),
                            math.cos(a) * math.cos(p) + math.sin(a) * math.cos(self.roll)
                            * math.sin(p))
        self.yaw_lead += (steady - self.yaw_lead) * min(1.0, dt / self.yaw_lag_s)
        self.heading += GRAVITY_MPS2 / self.airspeed * math.tan(self.roll) * dt
        self.north += (self.airspeed * math.cos(self.heading) + self.wind.north_mps) * dt
        self.east += (self.airspeed * math.sin(self.heading) + self.wind.east_mps) * dt

    def velocity(self) -> tuple[float, float, float]:
        return (self.airspeed * math.cos(self.heading) + self.wind.north_mps,
                self.airspeed * math.sin(self.heading) + self.wind.east_mps, 0.0)


def _telemetry(plane: _Plane, t: float, height: float, wind_message: bool) -> Telemetry:
    ms = round(t * 1000)
    lat, lon, _ = geodetic_from_ned(ORIGIN, plane.north, plane.east, -height)
    wind = None
    if wind_message:
        speed = plane.wind.speed_mps
        from_rad = math.atan2(plane.wind.east_mps, plane.wind.north_mps) + math.pi
        wind = WindSample(ms, from_rad, speed, 0.0)
    return Telemetry(
        1, ms, attitude=AttitudeSample(ms, plane.roll, plane.pitch, plane.yaw, 0.0, 0.0, 0.0),
        position=PositionSample(ms, math.degrees(lat), math.degrees(lon), 584.0 + height,
                                height, plane.velocity(), plane.heading),
        air_data=AirDataSample(ms, plane.airspeed, math.hypot(*plane.velocity()[:2]), 0.0, 50,
                               height),
        wind=wind)


def _observation(plane: _Plane, t: float, height: float,
                 target_ne: tuple[float, float]) -> FrameObservation:
    lat, lon, _ = geodetic_from_ned(ORIGIN, plane.north, plane.east, -height)
    uv, depth = project_points_ned(SIDE, np.array([[target_ne[0], target_ne[1], 0.0]]),
                                   np.array([plane.north, plane.east, -height]), plane.roll,
                                   plane.pitch, plane.yaw)
    u, v = float(uv[0, 0]), float(uv[0, 1])
    blob = None
    if depth[0] > 0.0 and 0.0 <= u <= SIDE.width_px - 1 and 0.0 <= v <= SIDE.height_px - 1:
        blob = Blob(1, 9, (u, v), (int(u) - 1, int(v) - 1, 3, 3), int(u) - 1, int(u) + 1,
                    np.array([[u, v]]))
    return FrameObservation(t, SIDE, plane.roll, plane.pitch, plane.yaw, lat, lon, height, blob)


def _fly(b: TrackingBehaviour, plane: _Plane, duration_s: float, *, height: float = 100.0,
         target_velocity: tuple[float, float] = (0.0, 0.0), delay_s: float = 0.33,
         wind_message: bool = True, show_target: bool = True,
         command_delay_s: float = 0.0) -> list[float]:
    """The behaviour in the loop: 25 Hz setpoints that reach the aircraft `command_delay_s`
    late, 10 Hz frames delivered `delay_s` late."""
    dt, frame_period = 0.04, 0.1
    pending: list[tuple[float, FrameObservation]] = []
    rolls: list[float] = []
    next_frame = 0.0
    roll_cmd = plane.roll
    in_flight: deque[tuple[float, float]] = deque()
    for k in range(round(duration_s / dt)):
        t = k * dt
        target = (target_velocity[0] * t, target_velocity[1] * t)
        if t >= next_frame:
            next_frame += frame_period
            obs = _observation(plane, t, height, target)
            if not show_target:
                obs = replace(obs, blob=None)
            pending.append((t + delay_s, obs))
        while pending and pending[0][0] <= t:
            b.observe_frame(pending.pop(0)[1])
        inputs = BehaviourInputs(t, _telemetry(plane, t, height, wind_message), None, LIMITS)
        if b.wants_command(inputs):
            sp = b.step(inputs)
            assert sp is not None
            assert math.isfinite(sp.roll_rad) and math.isfinite(sp.pitch_rad)
            in_flight.append((t + command_delay_s, sp.roll_rad))
            rolls.append(sp.roll_rad)
        while in_flight and in_flight[0][0] <= t + 1e-9:
            roll_cmd = in_flight.popleft()[1]
        plane.step(roll_cmd, dt)
    return rolls


def _start_plane(wind: WindNE, rng_m: float = 150.0, airspeed: float = 13.0) -> _Plane:
    # South of the target heading west: the target is out of the right wing.
    return _Plane(-rng_m, 0.0, 1.5 * math.pi, 0.0, airspeed, wind)


def test_closed_loop_eta_zero_orbit_has_the_theorem_eccentricity() -> None:
    wind = WindNE.from_meteorological(5.0, 0.0)
    b = behaviour(eta_bar_deg=0.0, design_wind_mps=5.0, settle_s=20.0)
    # eta = 0 keeps rho (Va + Vw cos(chi_w - psi)) at its value at capture: start near.
    rolls = _fly(b, _start_plane(wind, rng_m=100.0), 110.0)
    stats = b.orbit_statistics()
    assert stats["target_in_fov_fraction"] == 1.0
    assert stats["roll_limit_violations"] == 0
    assert max(abs(r) for r in rolls) <= math.radians(20.0) + 1e-12
    assert stats["orbit_eccentricity"] == pytest.approx(5.0 / 13.0, abs=0.03)


def _conserved_spread(b: TrackingBehaviour, wind: WindNE, airspeed: float) -> float:
    """Relative spread of rho (Va + wind along the heading of an eta = 0 orbit) over the
    settled orbit: the quantity Theorem 4.3.3's ellipse conserves."""
    data = np.array([row[:9] for row in b.samples if row[6] == 1.0 and row[0] > 30.0])
    rel_n, rel_e = data[:, 1] - data[:, 3], data[:, 2] - data[:, 4]
    tangent = np.arctan2(-rel_e, -rel_n) - 0.5 * math.pi
    value = np.hypot(rel_n, rel_e) * (airspeed + wind.north_mps * np.cos(tangent)
                                      + wind.east_mps * np.sin(tangent))
    return float(np.ptp(value) / np.mean(value))


def test_high_alpha_airframe_keeps_the_eta_zero_orbit_on_its_ellipse(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The Aerosonde flies the seed's Vw / Va at 18 m/s and 13 deg angle of attack, where its
    yaw leads its heading by alpha sin(phi). The law on the filtered crab conserves
    rho (Va + Vw cos) (the ellipse of eccentricity Vw / Va) with a still bearing; the body
    yaw instead walks the orbit outwards, and the unfiltered crab makes the loop ring."""
    wind = WindNE(-6.92, 0.0)
    alpha = math.radians(13.0)

    def fly() -> TrackingBehaviour:
        b = behaviour(eta_bar_deg=0.0, design_wind_mps=6.92, design_airspeed_mps=18.0,
                      design_altitude_m=150.0, settle_s=30.0, view_margin_deg=5.0,
                      phi_bar_deg=30.0)
        _fly(b, replace(_start_plane(wind, rng_m=200.0, airspeed=18.0), alpha=alpha), 220.0,
             height=150.0, command_delay_s=0.1)
        return b

    def bearing_swing_deg(b: TrackingBehaviour) -> float:
        return float(np.degrees(np.std([row[5] for row in b.samples if row[0] > 30.0])))

    b = fly()
    stats = b.orbit_statistics()
    assert stats["target_in_fov_fraction"] == 1.0
    assert stats["orbit_eccentricity"] == pytest.approx(6.92 / 18.0, abs=0.02)
    assert _conserved_spread(b, wind, 18.0) < 0.03 and bearing_swing_deg(b) < 0.3
    monkeypatch.setattr(tracking, "air_velocity_heading_rad", lambda *_: 0.0)
    body_yaw = fly()
    assert _conserved_spread(body_yaw, wind, 18.0) > 3.0 * _conserved_spread(b, wind, 18.0)
    monkeypatch.undo()
    monkeypatch.setattr(tracking, "CRAB_FILTER_S", 1e-3)
    raw = fly()
    assert bearing_swing_deg(raw) > 3.0 * bearing_swing_deg(b)


def test_closed_loop_eta_bar_30_orbit_is_rounder_than_eta_zero() -> None:
    wind = WindNE.from_meteorological(5.0, 0.0)
    b = behaviour(eta_bar_deg=30.0, design_wind_mps=5.0, settle_s=20.0)
    _fly(b, _start_plane(wind), 110.0)
    stats = b.orbit_statistics()
    assert stats["target_in_fov_fraction"] == 1.0
    ecc = stats["orbit_eccentricity"]
    assert ecc is not None and ecc < 5.0 / 13.0 - 0.02
    mean = stats["orbit_mean_range_m"]
    assert mean is not None and mean == pytest.approx(b.gains.standoff_m, rel=0.25)


def test_closed_loop_without_wind_message_estimates_it_from_gps() -> None:
    wind = WindNE.from_meteorological(5.0, 0.0)
    b = behaviour(eta_bar_deg=0.0, design_wind_mps=5.0, settle_s=20.0)
    _fly(b, _start_plane(wind, rng_m=100.0), 110.0, wind_message=False)
    report = b.report()
    assert report["wind_source"] == "gps_turn"
    stats = b.orbit_statistics()
    assert stats["target_in_fov_fraction"] == 1.0
    assert stats["orbit_eccentricity"] == pytest.approx(5.0 / 13.0, abs=0.04)


def test_closed_loop_moving_target_within_the_bound_stays_in_view() -> None:
    b = behaviour(design_target_speed_mps=4.0)
    _fly(b, _start_plane(WindNE(0.0, 0.0)), 90.0, target_velocity=(4.0, 0.0))
    assert b.orbit_statistics()["target_in_fov_fraction"] == 1.0
    assert b.losses == 0


def test_target_never_seen_loiters_and_searches_after_the_timeout() -> None:
    b = behaviour(acquire_timeout_s=3.0)
    plane = _start_plane(WindNE(0.0, 0.0))
    telemetry = _telemetry(plane, 2.0, 100.0, True)
    assert not b.wants_command(BehaviourInputs(2.0, telemetry, None, LIMITS))
    rolls = _fly(b, plane, 10.0, show_target=False)
    assert rolls and b.phase == "search"
    expected = search_roll_rad(13.0, replace(b.config.limits, altitude_m=100.0))
    assert all(r == pytest.approx(expected) for r in rolls)
    assert b.orbit_statistics()["target_in_fov_fraction"] is None


def test_lost_target_is_searched_for_and_reacquired() -> None:
    b = behaviour(design_wind_mps=0.0)
    plane = _start_plane(WindNE(0.0, 0.0))
    _fly(b, plane, 20.0)
    assert b.phase == "tracking"
    _fly_from(b, plane, 20.0, 6.0, show_target=False)
    assert b.phase == "search" and b.losses == 1
    _fly_from(b, plane, 26.0, 10.0, show_target=True)
    assert b.phase == "tracking" and b.reacquisitions == 1


def _fly_from(b: TrackingBehaviour, plane: _Plane, t0: float, duration_s: float,
              show_target: bool) -> None:
    dt = 0.04
    roll_cmd = plane.roll
    for k in range(round(duration_s / dt)):
        t = t0 + k * dt
        if k % 3 == 0:
            obs = _observation(plane, t, 100.0, (0.0, 0.0))
            b.observe_frame(obs if show_target else replace(obs, blob=None))
        inputs = BehaviourInputs(t, _telemetry(plane, t, 100.0, True), None, LIMITS)
        if b.wants_command(inputs):
            sp = b.step(inputs)
            assert sp is not None
            roll_cmd = sp.roll_rad
        plane.step(roll_cmd, dt)


def test_on_command_waits_for_the_operator() -> None:
    b = behaviour(on_command=1.0, acquire_timeout_s=0.0)
    plane = _start_plane(WindNE(0.0, 0.0))
    b.observe_frame(_observation(plane, 1.0, 100.0, (0.0, 0.0)))
    inputs = BehaviourInputs(1.1, _telemetry(plane, 1.1, 100.0, True), None, LIMITS)
    assert not b.wants_command(inputs)
    b.start_tracking(1.1)
    assert b.wants_command(inputs)
    b.stop_tracking()
    assert not b.wants_command(inputs)


def test_operator_search_point_is_orbited_until_the_target_is_acquired() -> None:
    from gcs.mqtt_commands import TrackTarget

    b = behaviour(on_command=1.0)
    # 400 m north of the target, heading north: the target is behind, out of the camera.
    plane = _Plane(400.0, 0.0, 0.0, 0.0, 13.0, WindNE(0.0, 0.0))
    lat, lon, _ = geodetic_from_ned(ORIGIN, 0.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="target_id 0"):
        b.track_target(TrackTarget(target_id=3))
    reply = b.track_target(TrackTarget(latitude_deg=math.degrees(lat),
                                       longitude_deg=math.degrees(lon)))
    assert reply["armed_s"] == 0.0
    _fly(b, plane, 90.0)
    assert b.status_counts.get("search_point", 0) > 0
    assert b.capture_s is not None and b.phase == "tracking"
    target, _ = b.track.estimate(90.0)
    north, east, _ = ned_from_geodetic(b.origin, lat, lon, 0.0)  # type: ignore[arg-type]
    assert math.hypot(target[0] - north, target[1] - east) < 2.0


@settings(max_examples=40, deadline=None)
@given(airspeed=st.floats(0.0, 40.0), wind=st.floats(0.0, 40.0),
       wind_from=st.floats(-math.pi, math.pi), height=st.floats(-20.0, 400.0),
       roll=st.floats(-1.2, 1.2), heading=st.floats(-10.0, 10.0),
       target_n=st.floats(-2000.0, 2000.0), target_e=st.floats(-2000.0, 2000.0),
       seen=st.booleans())
def test_setpoint_is_always_finite_and_within_the_roll_limit(
        airspeed: float, wind: float, wind_from: float, height: float, roll: float,
        heading: float, target_n: float, target_e: float, seen: bool) -> None:
    b = behaviour(acquire_timeout_s=0.0)
    w = WindNE.from_meteorological(wind, wind_from)
    plane = _Plane(0.0, 0.0, heading, roll, airspeed, w)
    if seen and height > 0.0:
        # Put a fix anywhere, even behind the aircraft: the behaviour must cope.
        b.track.add(0.9, target_n, target_e)
        b.last_seen_s = 0.9
        b.origin = ORIGIN
    inputs = BehaviourInputs(1.0, _telemetry(plane, 1.0, height, True), None, LIMITS)
    assert b.wants_command(inputs)
    sp = b.step(inputs)
    assert sp is not None
    assert math.isfinite(sp.roll_rad) and math.isfinite(sp.pitch_rad)
    assert abs(sp.roll_rad) <= math.radians(GAIN_DEFAULTS["phi_bar_deg"]) + 1e-12


# -- SITL flights with the daemon in the loop ------------------------------------------------


SPEEDUP = 20.0
"""A cap, not a pace: `gcs fly` runs the SITL in lockstep (sitl.lockstep), which holds every
step until the daemon has answered it, so a flight is the same at any speedup and any load
(tracking.csv and truth.csv of track_wind_6dof were byte-identical at 3 and at 50, at load
20) and these flights go as fast as the two processes can. They used to be paced at 2-3,
from before the lockstep, when a faster SITL left the daemon behind."""


def _gcs_fly(scenario: Path, report_dir: Path, speedup: float = SPEEDUP) -> dict[str, object]:
    env = {**os.environ, "MPLBACKEND": "Agg"}
    proc = subprocess.run(
        [sys.executable, "-m", "gcs", "fly", "--scenario", str(scenario), "--speedup",
         str(speedup), "--report-dir", str(report_dir)],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=170)
    assert proc.returncode == 0, proc.stderr[-2000:]
    report: dict[str, object] = json.loads((report_dir / "report.json").read_text())
    return report


def _shortened(tmp_path: Path, name: str, duration_s: float, **gains: float) -> Path:
    text = (ROOT / "examples" / f"{name}.toml").read_text()
    lines = [f"duration_s = {duration_s:g}" if line.startswith("duration_s") else line
             for line in text.splitlines()]
    for key, value in gains.items():
        lines = [line for line in lines if not line.startswith(f"{key} =")]
        lines.insert(lines.index("[gcs.gains]") + 1, f"{key} = {value!r}")
    text = "\n".join(lines) + "\n"
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return path


@pytest.mark.timeout(180)
def test_gcs_fly_wind_keeps_the_target_in_view_on_the_seed_orbit(tmp_path: Path) -> None:
    report = _gcs_fly(_shortened(tmp_path, "track_wind", 110.0), tmp_path / "wind")
    assert report["sitl_exit_status"] == 0
    assert report["target_in_fov_fraction"] is not None
    assert report["target_in_fov_fraction"] >= 0.99  # type: ignore[operator]
    assert report["roll_limit_violations"] == 0
    # eta_bar = 30 deg lets nu round the orbit off: below the eta = 0 ellipse's Vw / Va
    # (Theorem 4.3.3), as in the seed's Fig 4.12 (0.33).
    ecc = report["orbit_eccentricity"]
    assert ecc is not None and 0.1 < ecc < 5.0 / 13.0  # type: ignore[operator]
    assert (tmp_path / "wind" / "tracking_orbit.png").is_file()
    assert (tmp_path / "wind" / "tracking_image_plane.png").is_file()


@pytest.mark.timeout(300)
def test_gcs_fly_6dof_in_gusts_keeps_the_target_in_view_with_both_bearing_bounds(
        tmp_path: Path) -> None:
    """The 6-DOF Aerosonde at the seed's Vw / Va, light gusts, video 0.33 s late: in view for
    99 % of the frames with eta_bar 0 and 30 deg. At eta_bar = 0 the gusts move the conserved
    quantity each turn, so a 1.3-turn fit scatters about Vw / Va (0.26-0.53 turn by turn,
    0.42 over three turns, the seed's 0.42); eta_bar = 30 deg rounds the orbit below Vw / Va
    (seed 0.33)."""
    eccentricity = {}
    for eta_bar in (0.0, 30.0):
        name = f"eta_bar_{eta_bar:g}"
        report = _gcs_fly(_shortened(tmp_path, "track_wind_6dof", 180.0, eta_bar_deg=eta_bar),
                          tmp_path / name)
        assert report["sitl_exit_status"] == 0, name
        assert report["target_in_fov_fraction"] >= 0.99, name  # type: ignore[operator]
        assert report["roll_limit_violations"] == 0, name
        ecc = report["orbit_eccentricity"]
        assert isinstance(ecc, float), name
        eccentricity[eta_bar] = ecc
    assert 0.25 < eccentricity[0.0] < 0.6
    assert 0.1 < eccentricity[30.0] < 6.92 / 18.0


@pytest.mark.timeout(240)
def test_gcs_fly_6dof_without_gusts_flies_the_eta_zero_ellipse_of_theorem_4_3_3(
        tmp_path: Path) -> None:
    """Theorem 4.3.3 on the 6-DOF through MAVLink and the delayed video: eta = nu = 0 in a
    steady wind flies the conic of eccentricity Vw / Va (measured 0.388 against 0.384; the
    law on the body yaw instead of the air-velocity heading read 0.39 on an orbit that
    spiralled out of the view)."""
    path = _shortened(tmp_path, "track_wind_6dof", 160.0, eta_bar_deg=0.0)
    path.write_text(path.read_text().replace('gusts = "light"', 'gusts = "none"'))
    report = _gcs_fly(path, tmp_path / "calm_gusts")
    assert report["target_in_fov_fraction"] == 1.0
    assert report["orbit_eccentricity"] == pytest.approx(6.92 / 18.0, abs=0.02)
    samples = np.genfromtxt(tmp_path / "calm_gusts" / "tracking.csv", delimiter=",",
                            names=True)
    settled = (samples["tracking"] == 1.0) & (samples["time_s"] > 35.0)
    assert np.degrees(np.std(samples["bearing_rad"][settled])) < 0.5


@pytest.mark.timeout(180)
def test_gcs_fly_calm_and_moving_target_stay_in_view(tmp_path: Path) -> None:
    for name in ("track_calm", "track_moving"):
        report = _gcs_fly(_shortened(tmp_path, name, 45.0), tmp_path / name)
        assert report["target_in_fov_fraction"] >= 0.99, name  # type: ignore[operator]
        assert report["roll_limit_violations"] == 0
        assert report["min_range_m"] > 30.0  # type: ignore[operator]


def test_gcs_fly_refuses_an_unsafe_configuration_before_starting(tmp_path: Path) -> None:
    path = _shortened(tmp_path, "track_wind", 10.0, design_wind_mps=14.0)
    proc = subprocess.run(
        [sys.executable, "-m", "gcs", "fly", "--scenario", str(path), "--report-dir",
         str(tmp_path / "r")], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert "wind below airspeed" in proc.stderr and "allow_unsafe" in proc.stderr
