"""The laser behaviours (gcs/behaviours/laser_avoidance.py): configuration checks of Theorems
2.1.1 and 2.2.1, the pipeline's DISTANCE_SENSOR hook, the missions each planner uploads, and
the three example scenarios flown with `gcs fly` against a SITL process."""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import subprocess
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from flighttest.laser_flight import fly_laser_behaviour
from flighttest.laser_variants import required_clearance_m
from flighttest.prior_map import prior_map
from flighttest.scenario import load_flight_scenario
from gcs.behaviours import DistanceObservation, create_behaviour
from gcs.behaviours.laser_mission import PolylineTrack, distance_to_polyline_m
from gcs.behaviours.laser_reactive_behaviour import LaserReactiveBehaviour
from gcs.behaviours.rrt_behaviour import RRTBehaviour, simplify_polyline
from gcs.behaviours.scanning_behaviour import ScanningBehaviour
from gcs.codec import MavlinkCodec
from gcs.config_schema import GcsConfig
from gcs.pipeline import Pipeline, PipelineConfig
from gcs.vehicle_state import AirDataSample, AttitudeSample, PositionSample, Telemetry
from guidance.obstacle_map import ObstacleMap
from guidance.scanning_paths import (
    ScanningPath,
    circle_clearance_m,
    guaranteed_radius_m,
    tops_in_band,
)
from guidance.wind_turns import WindTurnSizing, loiter_bulge_m
from sitl.city import generate_city
from sitl.laser import (
    LaserReading,
    LaserSpec,
    distance_sensor_fields,
    gimbal_beam_body,
    gimbal_quaternion,
)
from sitl.sensor_streams import distance_sensor_message
from tests.gcs.conftest import PYTHON, ROOT
from tests.gcs.laser_missions import ALT_M, HOME, home_item, item_ne, waypoint_item
from vision.geodesy import geodetic_from_ned

# -- helpers -------------------------------------------------------------------------------


def _reading(t_s: float, north_m: float, east_m: float, yaw_rad: float,
             range_m: float | None, speed_mps: float = 13.0) -> DistanceObservation:
    """A forward laser reading with the telemetry of an aircraft at (north, east), level."""
    lat, lon, _ = geodetic_from_ned(HOME, north_m, east_m, -ALT_M)
    t_ms = round(t_s * 1000)
    pos = PositionSample(t_ms, math.degrees(lat), math.degrees(lon), HOME.alt_m + ALT_M, ALT_M,
                         (speed_mps * math.cos(yaw_rad), speed_mps * math.sin(yaw_rad), 0.0),
                         yaw_rad)
    att = AttitudeSample(t_ms, 0.0, 0.0, yaw_rad, 0.0, 0.0, 0.0)
    tel = Telemetry(1, t_ms, attitude=att, position=pos)
    return DistanceObservation(t_s, range_m, 0.2, 150.0, 0, tel)


def _reactive(**gains: float) -> LaserReactiveBehaviour:
    b = create_behaviour(GcsConfig(behaviour="laser_reactive", gains=gains))
    assert isinstance(b, LaserReactiveBehaviour)
    return b


def _scanning(**gains: float) -> ScanningBehaviour:
    b = create_behaviour(GcsConfig(behaviour="scanning", gains=gains))
    assert isinstance(b, ScanningBehaviour)
    return b


# -- configuration: the theorems' conditions -----------------------------------------------


def test_z_l_below_3R_is_refused_when_the_behaviour_is_built() -> None:
    with pytest.raises(ValueError, match=r"Theorem 2\.1\.1"):
        _reactive(turn_radius_m=30.0, z_l_m=80.0, z_w_m=55.0)
    assert _reactive(turn_radius_m=30.0, z_l_m=90.0, z_w_m=55.0).config.z_l_m == 90.0


def test_gcs_fly_refuses_z_l_below_3R_before_starting_the_sitl(tmp_path: Path) -> None:
    text = (ROOT / "examples/building.toml").read_text(encoding="utf-8")
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace("z_l_m = 90.0", "z_l_m = 60.0"), encoding="utf-8")
    done = subprocess.run([PYTHON, "-m", "gcs", "fly", "--scenario", str(bad), "--report-dir",
                           str(tmp_path / "r")], cwd=ROOT, capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 2
    assert "z_l >= 3R" in done.stderr
    assert not (tmp_path / "r" / "report.json").exists()


def test_unknown_gain_is_refused_by_name() -> None:
    with pytest.raises(ValueError, match="z_x_m"):
        _reactive(z_x_m=1.0)


@pytest.mark.parametrize(("gains", "bound"), [
    ({"max_deviation_deg": 40.0, "circles_ahead": 2}, "angle bound"),
    ({"max_deviation_deg": 50.0, "circles_ahead": 2, "laser_range_m": 100.0}, "range bound"),
])
def test_scanning_design_outside_theorem_2_2_1_is_refused_naming_the_bound(
        gains: dict[str, float], bound: str) -> None:
    with pytest.raises(ValueError, match=bound):
        _scanning(**gains)


def test_scanning_without_the_guarantee_reports_which_bound_fails() -> None:
    b = _scanning(max_deviation_deg=50.0, circles_ahead=2, laser_range_m=100.0,
                  require_detection_guarantee=0)
    g = b.report()["report_fields"]["detection_guarantee"]  # type: ignore[index]
    assert g["holds"] is False and g["angle_bound_ok"] is True and g["range_bound_ok"] is False
    assert g["min_laser_range_m"] > 100.0
    assert "range bound" in g["failures"][0]


def test_a_shorter_sensor_than_configured_withdraws_the_guarantee() -> None:
    b = _scanning(max_deviation_deg=50.0, circles_ahead=2, laser_range_m=150.0)
    b.mission_downloaded([home_item(), waypoint_item(600.0, 0.0)])
    obs = _reading(1.0, 0.0, 0.0, 0.0, None)
    b.observe_distance(DistanceObservation(obs.time_s, None, 0.2, 110.0, 0, obs.telemetry))
    g = b.report()["report_fields"]["detection_guarantee"]  # type: ignore[index]
    assert g["holds"] is False and g["laser_range_m"] == 110.0


# -- the pipeline hook ---------------------------------------------------------------------


class _Recorder:
    name = "recorder"

    def __init__(self) -> None:
        self.seen: list[DistanceObservation] = []

    def wants_command(self, state: Any) -> bool:
        return False

    def step(self, inputs: Any) -> None:
        return None

    def hand_back(self, inputs: Any, reason: str) -> None:
        return None

    def report(self) -> dict[str, object]:
        return {}

    def observe_distance(self, obs: DistanceObservation) -> None:
        self.seen.append(obs)


def _decoded(msg: Any) -> Any:
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    (out,) = MavlinkCodec().decode(bytes(msg.pack(mav)))
    return out


def test_pipeline_hands_distance_sensor_readings_to_the_behaviour() -> None:
    rec = _Recorder()
    pipeline = Pipeline(PipelineConfig(), rec)
    for current, quality in ((8734, 100), (15000, 1)):
        msg = mavlink2.MAVLink_distance_sensor_message(
            1500, 20, 15000, current, mavlink2.MAV_DISTANCE_SENSOR_LASER, 0,
            mavlink2.MAV_SENSOR_ROTATION_NONE, 1, signal_quality=quality)
        assert pipeline.on_message(_decoded(msg)) == []
    hit, miss = rec.seen
    assert hit.range_m == pytest.approx(87.34) and hit.max_range_m == 150.0
    assert hit.time_s == pytest.approx(1.5) and hit.orientation == 0
    assert miss.range_m is None


@pytest.mark.parametrize(("pan_deg", "tilt_deg"), [(0.0, 0.0), (20.0, -5.0), (-41.0, 12.0)])
def test_a_gimballed_reading_reaches_the_behaviour_with_its_beam_through_the_wire(
        pan_deg: float, tilt_deg: float) -> None:
    """The SITL's DISTANCE_SENSOR of a gimballed laser (MAV_SENSOR_ROTATION_CUSTOM and the
    sensor quaternion, float32 on the wire) gives the pipeline's behaviour the beam the
    gimbal pointed; the fixed laser's (ROTATION_NONE, quaternion 0) gives body x."""
    pan, tilt = math.radians(pan_deg), math.radians(tilt_deg)
    reading = LaserReading(1.5, 87.34, 87.3, 0, gimbal_quaternion(pan, tilt))
    spec = LaserSpec()
    rec = _Recorder()
    pipeline = Pipeline(PipelineConfig(), rec)
    for q in (reading.quaternion, None):
        msg = distance_sensor_message(distance_sensor_fields(reading, spec), 1500, 0.1,
                                      quaternion=q)
        assert pipeline.on_message(_decoded(msg)) == []
    gimballed, fixed = rec.seen
    assert gimballed.orientation == mavlink2.MAV_SENSOR_ROTATION_CUSTOM
    assert gimballed.range_m == pytest.approx(87.34)
    assert gimballed.beam_body == pytest.approx(tuple(gimbal_beam_body(pan, tilt)), abs=1e-6)
    assert fixed.orientation == mavlink2.MAV_SENSOR_ROTATION_NONE
    assert fixed.beam_body == (1.0, 0.0, 0.0)


def test_a_return_is_placed_along_the_beam_the_reading_reports() -> None:
    """Aircraft at (100, 0) heading north, 100 m return: body x puts it at (200, 0); a
    gimbal panned 20 deg right (CUSTOM, its quaternion) at (100 + 100 cos 20, 100 sin 20).
    CUSTOM without a valid quaternion, and any other orientation, place nothing, counted."""
    pan = math.radians(20.0)
    b = _reactive()
    b.mission_downloaded([home_item(), waypoint_item(1200.0, 0.0)])
    fixed = _reading(10.0, 100.0, 0.0, 0.0, 100.0)
    b.observe_distance(fixed)
    b.observe_distance(dataclasses.replace(
        fixed, orientation=mavlink2.MAV_SENSOR_ROTATION_CUSTOM,
        quaternion=gimbal_quaternion(pan, 0.0)))
    assert b.memory is not None
    assert b.memory.points_ne() == pytest.approx(
        np.array([[200.0, 0.0], [100.0 + 100.0 * math.cos(pan), 100.0 * math.sin(pan)]]),
        abs=1e-6)  # nanometres of geodesy round-off in the position
    for orientation, q in ((mavlink2.MAV_SENSOR_ROTATION_CUSTOM, (0.0, 0.0, 0.0, 0.0)),
                           (mavlink2.MAV_SENSOR_ROTATION_CUSTOM, None),
                           (mavlink2.MAV_SENSOR_ROTATION_CUSTOM, (2.0, 0.0, 0.0, 0.0)),
                           (mavlink2.MAV_SENSOR_ROTATION_PITCH_270, None)):
        b.observe_distance(dataclasses.replace(fixed, orientation=orientation, quaternion=q))
    assert len(b.memory) == 2 and b.counters["readings_unknown_direction"] == 4
    assert [e["kind"] for e in b.events].count("reading_refused") == 1


# -- laser_reactive: the uploaded plan -------------------------------------------------------


@settings(max_examples=40, deadline=None)
# along <= 148 m: with 20 m aside the return stays inside the laser's 150 m (at 149 m and 18 m
# it lay past the end of the beam, a reading the behaviour rightly ignores).
@given(along=st.floats(100.0, 148.0), lateral=st.floats(-20.0, 20.0))
def test_reactive_upload_goes_round_the_point_and_ends_on_the_original_path(
        along: float, lateral: float) -> None:
    """One return ahead: the uploaded path ends at the original waypoint and keeps from the
    point at least z_w z_l / sqrt(z_l^2 + (z_w + |lateral|)^2): the distance to the leg
    from the corner (z_w beside the point) back to the resume point on the original path
    (z_l past it, |lateral| to the far side at worst); the triangle side before the corner
    is farther, z_w z_l / sqrt(z_l^2 + z_w^2)."""
    b = _reactive(turn_radius_m=30.0, z_l_m=90.0, z_w_m=55.0)
    b.mission_downloaded([home_item(), waypoint_item(1200.0, 0.0)])
    assert b.take_mission() is None
    point = np.array([100.0 + along, lateral])
    rng_m = float(np.hypot(along, lateral))
    # The beam is along the heading, so aim the aircraft at the point.
    yaw = math.atan2(lateral, along)
    b.observe_distance(_reading(10.0, 100.0, 0.0, yaw, rng_m))
    items = b.take_mission()
    assert items is not None and items[0] == home_item()
    path = np.array([(100.0, 0.0), *(item_ne(i) for i in items[1:])])
    assert np.allclose(path[-1], (1200.0, 0.0), atol=0.01)
    bound = 55.0 * 90.0 / math.hypot(90.0, 55.0 + abs(lateral))
    # 0.02 m: waypoints travel as degE7 (about 1 cm).
    assert distance_to_polyline_m(point[None, :], path)[0] >= bound - 0.02
    # The resume point lies on the original path, z_l past the point.
    assert abs(path[-2, 1]) < 0.01 and path[-2, 0] == pytest.approx(point[0] + 90.0, abs=0.5)


def test_reactive_keeps_its_plan_until_a_new_point_threatens_it() -> None:
    b = _reactive()
    b.mission_downloaded([home_item(), waypoint_item(1200.0, 0.0)])
    b.observe_distance(_reading(10.0, 100.0, 0.0, 0.0, 149.0))
    assert b.take_mission() is not None
    b.observe_distance(_reading(10.3, 104.0, 0.0, 0.0, 145.0))  # the same point again
    assert b.take_mission() is None
    fields = b.report()["report_fields"]
    assert fields["avoidances"] == 1  # type: ignore[index]


# -- scanning: the uploaded path and the escape -----------------------------------------------


def test_scanning_mission_is_a_chain_of_touching_circles_flown_alternately() -> None:
    b = _scanning(turn_radius_m=30.0, max_deviation_deg=50.0, circles_ahead=2)
    b.mission_downloaded([home_item(), waypoint_item(600.0, 0.0)])
    b.observe_distance(_reading(1.0, 5.0, 0.0, 0.0, None))
    items = b.take_mission()
    assert items is not None
    loiters = [i for i in items[1:] if i.command == mavlink2.MAV_CMD_NAV_LOITER_TURNS]
    assert items[1].command == mavlink2.MAV_CMD_NAV_WAYPOINT
    assert items[-1].command == mavlink2.MAV_CMD_NAV_WAYPOINT
    assert np.allclose(item_ne(items[-1]), (600.0, 0.0), atol=0.01)
    centres = np.array([item_ne(i) for i in loiters])
    gaps = np.hypot(*np.diff(centres, axis=0).T)
    assert np.allclose(gaps, 60.0, atol=0.05)
    signs = np.sign([i.param3 for i in loiters])
    assert np.all(signs[1:] == -signs[:-1]) and np.all(np.abs([i.param3 for i in loiters]) == 30.0)
    # Interior arcs sweep 2 psi_m (heading within psi_d +/- psi_m).
    assert np.allclose([i.param1 for i in loiters[1:-1]], 100.0 / 360.0, atol=1e-6)
    # The first arc starts R ahead of the aircraft, where the lead-in waypoint is.
    assert item_ne(items[1])[0] >= 5.0 + 30.0 - 1e-6


def test_a_return_on_the_path_orbits_the_current_circle_then_escapes_on_a_touching_one() -> None:
    b = _scanning(turn_radius_m=30.0, max_deviation_deg=50.0, circles_ahead=2)
    b.mission_downloaded([home_item(), waypoint_item(600.0, 0.0)])
    b.observe_distance(_reading(1.0, 5.0, 0.0, 0.0, None))
    assert b.take_mission() is not None
    arc = b._arcs[b._arc_index]
    # The aircraft half way along its current arc (a switch point lies on two circles).
    c0 = arc.circle.centre
    b_start = math.atan2(arc.start_ne[1] - c0[1], arc.start_ne[0] - c0[0])
    b_mid = b_start + arc.circle.direction * 0.5 * arc.sweep_rad
    start = c0 + 30.0 * np.array([math.cos(b_mid), math.sin(b_mid)])
    # A return on the path ahead (an obstacle on a later circle), the beam aimed at it.
    target = b._path_ne[np.argmin(np.abs(np.hypot(*(b._path_ne - start).T) - 100.0))]
    aim = target - start
    b.observe_distance(_reading(2.0, start[0], start[1], math.atan2(aim[1], aim[0]),
                                float(np.hypot(*aim))))
    orbit_items = b.take_mission()
    assert orbit_items is not None and len(orbit_items) == 2
    loiter = orbit_items[1]
    assert loiter.command == mavlink2.MAV_CMD_NAV_LOITER_UNLIM
    centre = np.array(item_ne(loiter))
    assert np.allclose(centre, arc.circle.centre, atol=0.05)
    assert loiter.param3 == arc.circle.direction * 30.0
    # Fly the orbit: nothing answers, so the free heading nearest the goal (north) is chosen.
    bearing0 = b_mid
    t = 2.0
    items = None
    for k in range(1, 120):
        t += 0.33
        bearing = bearing0 + arc.circle.direction * k * math.radians(9.0)
        pos = centre + 30.0 * np.array([math.cos(bearing), math.sin(bearing)])
        b.observe_distance(_reading(t, pos[0], pos[1],
                                    bearing + arc.circle.direction * 0.5 * math.pi, None))
        items = b.take_mission()
        if items is not None:
            break
    assert items is not None, "no escape uploaded after a free orbit"
    kinds = [i.command for i in items[1:]]
    assert kinds[0] == mavlink2.MAV_CMD_NAV_WAYPOINT
    exit_pt = np.array(item_ne(items[1]))
    assert abs(float(np.hypot(*(exit_pt - centre))) - 30.0) < 0.05
    first = items[2]
    assert first.command == mavlink2.MAV_CMD_NAV_LOITER_TURNS
    assert float(np.hypot(*(np.array(item_ne(first)) - centre))) == pytest.approx(60.0, abs=0.05)
    report = b.report()["report_fields"]
    assert report["scan_orbits"] == 1 and report["scan_escapes"] == 1  # type: ignore[index]



def _windy_return(t_s: float, north_m: float, east_m: float, yaw_rad: float,
                  wind_ne: tuple[float, float], range_m: float | None) -> DistanceObservation:
    """A reading (`range_m`, None: no return) from an aircraft flying at 13 m/s through the
    air along `yaw_rad` in the wind `wind_ne`, with VFR_HUD: the wind the behaviour measures
    is `wind_ne`."""
    lat, lon, _ = geodetic_from_ned(HOME, north_m, east_m, -ALT_M)
    t_ms = round(t_s * 1000)
    v = (13.0 * math.cos(yaw_rad) + wind_ne[0], 13.0 * math.sin(yaw_rad) + wind_ne[1], 0.0)
    pos = PositionSample(t_ms, math.degrees(lat), math.degrees(lon), HOME.alt_m + ALT_M, ALT_M,
                         v, yaw_rad)
    att = AttitudeSample(t_ms, 0.0, 0.0, yaw_rad, 0.0, 0.0, 0.0)
    air = AirDataSample(t_ms, 13.0, math.hypot(v[0], v[1]), 0.0, 50, ALT_M)
    return DistanceObservation(t_s, range_m, 0.2, 150.0, 0,
                               Telemetry(1, t_ms, attitude=att, position=pos, air_data=air))


@pytest.mark.parametrize("wind_ne", [(0.0, 7.0), (0.0, 2.0)])
def test_an_orbit_beyond_the_wind_its_circle_holds_is_centred_half_its_bulge_upwind(
        wind_ne: tuple[float, float]) -> None:
    """7 m/s from the west: the 35.7 m circles (Theorem 2.2.1's cap) need 48.6 m, so the
    loiter about the current circle would be blown D = 19.4 m east of it; its centre goes
    D / 2 west, the event says the guarantee does not hold off the circle. In 2 m/s the
    circle holds and the orbit is centred on it, as before."""
    b = _scanning(turn_radius_m=30.0, max_deviation_deg=50.0, circles_ahead=2)
    b.mission_downloaded([home_item(), waypoint_item(600.0, 0.0)])
    b.observe_distance(_windy_return(1.0, 5.0, 0.0, 0.0, wind_ne, None))
    assert b.take_mission() is not None
    radius = b.spec.turn_radius_m
    arc = b._arcs[b._arc_index]
    c0 = arc.circle.centre
    b_start = math.atan2(arc.start_ne[1] - c0[1], arc.start_ne[0] - c0[0])
    b_mid = b_start + arc.circle.direction * 0.5 * arc.sweep_rad
    start = c0 + radius * np.array([math.cos(b_mid), math.sin(b_mid)])
    target = b._path_ne[np.argmin(np.abs(np.hypot(*(b._path_ne - start).T) - 100.0))]
    aim = target - start
    b.observe_distance(_windy_return(2.0, start[0], start[1], math.atan2(aim[1], aim[0]),
                                     wind_ne, float(np.hypot(*aim))))
    items = b.take_mission()
    assert items is not None and items[1].command == mavlink2.MAV_CMD_NAV_LOITER_UNLIM
    centre = np.array(item_ne(items[1]))
    assert items[1].param3 == pytest.approx(arc.circle.direction * radius, abs=1e-3)
    speed = math.hypot(*wind_ne)
    bulge = loiter_bulge_m(13.0, speed, math.radians(40.0), radius)
    kinds = [e["kind"] for e in b.report()["report_fields"]["planner_events"]]
    if speed > 5.0:
        assert radius == pytest.approx(guaranteed_radius_m(math.radians(50.0), 2, 150.0))
        assert bulge == pytest.approx(1.5 * ((13.0 + 7.0) ** 2 / (
            9.80665 * math.tan(math.radians(40.0))) - radius), rel=1e-3)
        assert centre == pytest.approx(c0 + np.array([0.0, -0.5 * bulge]), abs=0.05)
        assert "orbit_beyond_envelope" in kinds
    else:
        assert bulge == 0.0
        assert centre == pytest.approx(c0, abs=0.05)
        assert "orbit_beyond_envelope" not in kinds



def _scanning_joined_in(wind_ne: tuple[float, float]
                        ) -> tuple[ScanningBehaviour, float, np.ndarray]:
    """A scanning behaviour (30 m circles, 50 deg, two circles ahead) that has joined its
    path north to (600, 0) in the wind `wind_ne`: it, its planning radius, and the start of
    the arc it flies."""
    b = _scanning(turn_radius_m=30.0, max_deviation_deg=50.0, circles_ahead=2)
    b.mission_downloaded([home_item(), waypoint_item(600.0, 0.0)])
    b.observe_distance(_windy_return(1.0, 5.0, 0.0, 0.0, wind_ne, None))
    assert b.take_mission() is not None
    return b, b.spec.turn_radius_m, np.array(b._arcs[b._arc_index].start_ne)


@pytest.mark.parametrize("wind_ne", [(0.0, 7.0), (0.0, 2.0)])
def test_beyond_the_envelope_a_circle_is_a_free_escape_only_as_far_as_its_orbit_strays(
        wind_ne: tuple[float, float]) -> None:
    """A return 20 m outside the next circle, on its far side from the path: outside the
    12 m threat clearance, so in 2 m/s the aircraft flies on. In 7 m/s from the west the
    orbit about that circle strays half its bulge (9.7 m for 35.7 m) beyond it, so the
    circle is no free escape and the aircraft orbits the one it is on (city_laser 0057: an
    orbit blown 21 m beyond its circle onto a building the beam never returned)."""
    b, radius, start = _scanning_joined_in(wind_ne)
    nxt = b._arcs[b._arc_index + 1].circle
    out = np.array([0.0, math.copysign(1.0, nxt.east_m)])  # away from the path (north)
    point = nxt.centre + (radius + 20.0) * out
    aim = point - start
    b.observe_distance(_windy_return(1.3, start[0], start[1], math.atan2(aim[1], aim[0]),
                                     wind_ne, float(np.hypot(*aim))))
    orbit = b.take_mission()
    if math.hypot(*wind_ne) > 5.0:
        assert orbit is not None and orbit[1].command == mavlink2.MAV_CMD_NAV_LOITER_UNLIM
        assert b.state == "orbit"
    else:
        assert orbit is None and b.state == "follow"


@pytest.mark.parametrize("wind_ne", [(0.0, 7.0), (0.0, 2.0)])
def test_beyond_the_envelope_a_return_threatens_the_path_as_far_as_its_arcs_are_blown_out(
        wind_ne: tuple[float, float]) -> None:
    """A return 25 m inside the third circle from its arc (the circle entered next is far
    from it): no threat by the 12 m clearance in 2 m/s; in 7 m/s the arcs are blown
    out as far as the loiter (19.4 m), so it threatens the path and the aircraft orbits
    (city_laser 0069: a building 18.8 m from the path was let pass and hit in the tailwind)."""
    b, radius, start = _scanning_joined_in(wind_ne)
    arc = b._arcs[b._arc_index + 2]
    mid = np.array(ScanningPath(b.spec, (arc,)).poses_at_distances(
        np.array([0.5 * arc.length_m]))[0, :2])
    inward = (arc.circle.centre - mid) / radius
    point = mid + 25.0 * inward
    assert float(np.min(distance_to_polyline_m(point[None, :], b._path_ne))) == \
        pytest.approx(25.0, abs=0.5)
    assert circle_clearance_m(b._arcs[b._arc_index + 1].circle, radius, point[None, :]) > 22.0
    aim = point - start
    assert float(np.hypot(*aim)) < 150.0
    b.observe_distance(_windy_return(1.3, start[0], start[1], math.atan2(aim[1], aim[0]),
                                     wind_ne, float(np.hypot(*aim))))
    orbit = b.take_mission()
    kinds = [e["kind"] for e in b.report()["report_fields"]["planner_events"]]
    if math.hypot(*wind_ne) > 5.0:
        assert orbit is not None and b.state == "orbit" and "detection" in kinds
    else:
        assert orbit is None and b.state == "follow"

# -- geometry helpers --------------------------------------------------------------------


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_distance_to_polyline_matches_dense_sampling(seed: int) -> None:
    rng = np.random.default_rng(seed)
    poly = rng.uniform(-50, 50, (int(rng.integers(2, 6)), 2))
    pts = rng.uniform(-80, 80, (20, 2))
    s = np.linspace(0.0, 1.0, 4001)
    dense = np.vstack([a + s[:, None] * (b - a) for a, b in itertools.pairwise(poly)])
    brute = np.min(np.hypot(*(pts[:, None, :] - dense[None, :, :]).transpose(2, 0, 1)), axis=1)
    got = distance_to_polyline_m(pts, poly)
    assert np.all(got <= brute + 1e-9) and np.all(brute - got < 0.05)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10_000), tol=st.floats(0.1, 5.0))
def test_simplified_polyline_stays_within_its_tolerance(seed: int, tol: float) -> None:
    rng = np.random.default_rng(seed)
    pts = np.cumsum(rng.normal(0.0, 3.0, (40, 2)), axis=0)
    out = simplify_polyline(pts, tol)
    assert np.allclose(out[0], pts[0]) and np.allclose(out[-1], pts[-1])
    assert np.all(distance_to_polyline_m(pts, out) <= tol + 1e-9)


def test_track_passes_vertices_by_half_plane_and_reports_cross_track() -> None:
    track = PolylineTrack(np.array([[0.0, 0.0], [100.0, 0.0], [100.0, 100.0]]))
    assert track.advance(np.array([50.0, 3.0])) == 0
    assert track.cross_track_m(np.array([50.0, 3.0])) == pytest.approx(3.0)
    assert track.advance(np.array([101.0, 10.0])) == 1
    assert track.cross_track_m(np.array([101.0, 10.0])) == pytest.approx(-1.0)


# -- the example scenarios flown with `gcs fly` ------------------------------------------------

# Speedups the 2-core machine sustains with the daemon in the loop. The RRT plans inside the
# daemon's loop (about 0.5 s of wall time) and its reactive tier is a mission upload, so its
# scenario flies slower and alone: wall-clock latency becomes vehicle-time delay times the
# speedup, and beside two other flights its uploads took 2.5 s of vehicle time and the
# clearance fell from 12.9 m to 5.2 m (docs/laser-planning.md, limits).
FLIGHTS = ({"building": 8.0, "city_laser": 8.0}, {"rrt_city": 2.0})


@pytest.fixture(scope="module")
def flights(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[int, dict[str, Any]]]:
    """The three scenarios, the first two concurrently, then rrt_city alone:
    name -> (exit status, merged report)."""
    base = tmp_path_factory.mktemp("laser")
    out = {}
    for group in FLIGHTS:
        procs = {name: subprocess.Popen(
            [PYTHON, "-m", "gcs", "fly", "--scenario", str(ROOT / f"examples/{name}.toml"),
             "--speedup", str(speedup), "--report-dir", str(base / name)], cwd=ROOT,
            stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            for name, speedup in group.items()}
        for name, proc in procs.items():
            status = proc.wait(timeout=170)
            report = json.loads((base / name / "report.json").read_text(encoding="utf-8"))
            out[name] = (status, report)
    return out


def test_building_is_avoided_and_the_original_path_rejoined(
        flights: dict[str, tuple[int, dict[str, Any]]]) -> None:
    status, r = flights["building"]
    assert status == 0 and r["ended_by"] == "duration"
    assert r["collided"] is False and r["min_clearance_m"] > 5.0
    assert r["avoidances"] >= 1 and r["rejoined_original_path"] >= 1
    assert r["max_cross_track_m"] > 30.0  # it did leave the path...
    assert r["final_cross_track_m"] < 3.0  # ...and is back on it
    assert r["laser_returns"] > 0 and r["laser_returns_received"] > 0
    assert any(e["kind"] == "plan" for e in r["planner_events"])


def test_city_scanning_flight_keeps_clear_with_the_guarantee_in_force(
        flights: dict[str, tuple[int, dict[str, Any]]]) -> None:
    status, r = flights["city_laser"]
    assert status == 0 and r["collided"] is False
    g = r["detection_guarantee"]
    assert g["holds"] is True and g["failures"] == []
    assert g["min_deviation_deg"] == pytest.approx(45.0)  # n = 2: the corrected angle bound
    assert g["vertical"]["verified"] is True  # checked against the city flown (gcs fly's map)
    assert r["scan_orbits"] >= 1 and r["scan_escapes"] >= 1
    kinds = [e["kind"] for e in r["planner_events"]]
    assert kinds.index("detection") < kinds.index("escape")


def test_rrt_plans_through_the_known_city_and_replans_round_the_popup(
        flights: dict[str, tuple[int, dict[str, Any]]]) -> None:
    status, r = flights["rrt_city"]
    assert status == 0 and r["collided"] is False and r["min_clearance_m"] > 5.0
    assert r["known_obstacles_in_map"] == 10
    assert r["popup_points"] >= 1
    # The pop-up is hidden by the known block until it is inside the local band of Fig 3.1,
    # judged by the TTC left once the plan is on board (the upload takes seconds).
    first = r["first_threat"]
    assert first["tier"] == "local" and 3.0 <= first["time_on_board_s"] < 10.0
    assert first["time_to_collision_s"] >= first["time_on_board_s"] + 1.0
    assert r["tier_decisions"]["local"] >= 1
    plans = [e for e in r["planner_events"] if e["kind"] == "plan"]
    assert plans[0]["detail"].startswith("a priori RRT*")
    assert plans[1]["detail"] == "local RRT* detour" or \
        plans[1]["detail"].startswith("local RRT* detour")


def test_rrt_popup_inside_the_local_horizon_gets_a_local_detour_clear_by_the_margin() -> None:
    b = create_behaviour(GcsConfig(behaviour="rrt", gains={"seed": 3}))
    assert isinstance(b, RRTBehaviour)
    b.mission_downloaded([home_item(), waypoint_item(600.0, 0.0)])
    b.observe_distance(_reading(1.0, 0.0, 0.0, 0.0, None))
    first = b.take_mission()
    assert first is not None  # the a priori plan: a straight line on an empty map
    assert all(abs(item_ne(i)[1]) < 0.05 for i in first[1:])
    b.mission_result(None)
    b.observe_distance(_reading(2.0, 13.0, 0.0, 0.0, None))
    # A return 80 m ahead: TTC about (80 - 4 - 12) / 13 = 4.9 s, the local tier's horizon.
    b.observe_distance(_reading(8.0, 100.0, 0.0, 0.0, 80.0))
    items = b.take_mission()
    assert items is not None
    fields = b.report()["report_fields"]
    assert fields["tier_decisions"]["local"] == 1  # type: ignore[index]
    path = np.array([item_ne(i) for i in items[1:]])
    assert path[0, 0] > 100.0  # the plan starts ahead of the aircraft (the lead point)
    s = np.linspace(0.0, 1.0, 50)
    dense = np.vstack([a + s[:, None] * (c - a) for a, c in itertools.pairwise(path)])
    # 4 m pop-up circle + 12 m margin, less the chord of the thinned Dubins samples.
    assert distance_to_polyline_m(np.array([[180.0, 0.0]]), dense)[0] >= 16.0 - 1.0
    assert np.allclose(path[-1], (600.0, 0.0), atol=0.05)


def _rrt_after_a_priori(**gains: float) -> RRTBehaviour:
    """An rrt behaviour on an empty map, its a priori plan (0, 0) -> (600, 0) uploaded."""
    b = create_behaviour(GcsConfig(behaviour="rrt", gains={"seed": 3, **gains}))
    assert isinstance(b, RRTBehaviour)
    b.mission_downloaded([home_item(), waypoint_item(600.0, 0.0)])
    b.observe_distance(_reading(1.0, 0.0, 0.0, 0.0, None))
    assert b.take_mission() is not None
    b.mission_result(None)
    b.observe_distance(_reading(2.0, 13.0, 0.0, 0.0, None))
    return b


def test_a_reactive_manoeuvre_is_not_overridden_by_an_upper_tier_while_it_stays_clear() -> None:
    """The cause of the rrt_city collision with the block at 280 m: the reactive plan is clear
    by construction, so on the next reading the old rules released it ("reactive released"),
    the local "back onto the path" plan found nothing blocked, counted that as a failure and
    escalated to a global RRT* replan that replaced the manoeuvre before it was flown."""
    b = _rrt_after_a_priori()
    # A return 50 m ahead: TTC (50 - 4 - 12) / 13 = 2.6 s, the reactive tier.
    b.observe_distance(_reading(6.0, 100.0, 0.0, 0.0, 50.0))
    items = b.take_mission()
    assert items is not None
    assert str(b.events[-1]["detail"]).startswith("reactive tier")
    b.mission_result(None)
    path = np.array([item_ne(i) for i in items[1:]])
    assert distance_to_polyline_m(np.array([[150.0, 0.0]]), path)[0] > 12.0 + 4.0
    for k in range(1, 4):  # the manoeuvre flies on, the laser sees nothing new
        b.observe_distance(_reading(6.0 + k / 3.0, 100.0 + 4.3 * k, 1.0 * k, 0.3, None))
        assert b.take_mission() is None
    fields: Any = b.report()["report_fields"]
    assert fields["tier_decisions"] == {"reactive": 1, "local": 0, "global": 0}
    assert fields["plans_kept"] == 3


def test_a_blocked_local_plan_is_replanned_at_once_not_flown_into_the_reactive_band() -> None:
    """The old rules replanned only on a change of tier, so a local detour blocked by more of
    the wall was flown on until its TTC fell below 3 s and the reactive tier took over."""
    b = _rrt_after_a_priori()
    b.observe_distance(_reading(8.0, 100.0, 0.0, 0.0, 80.0))  # TTC 4.9 s: local
    first = b.take_mission()
    assert first is not None
    b.mission_result(None)
    path = np.array([item_ne(i) for i in first[1:]])
    # A point seen on the detour itself, 6 s ahead along it: that plan is now blocked.
    cum = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path, axis=0).T))])
    s = 13.0 * 6.0 + float(np.hypot(*(path[0] - (113.0, 0.0))))
    k = int(np.searchsorted(cum, s))
    point = path[k - 1] + (s - cum[k - 1]) / (cum[k] - cum[k - 1]) * (path[k] - path[k - 1])
    rel = point - (113.0, 0.0)
    b.observe_distance(_reading(9.0, 113.0, 0.0, math.atan2(rel[1], rel[0]),
                                float(np.hypot(*rel))))
    second = b.take_mission()
    assert second is not None
    assert str(b.events[-1]["detail"]).startswith("local RRT* detour")
    fields: Any = b.report()["report_fields"]
    assert fields["tier_decisions"]["local"] == 2
    assert fields["tier_handovers"] == 0


@pytest.mark.parametrize(("fixed_s", "per_item_s"), [(0.5, 0.15), (1.8, 0.12)])
def test_a_replan_longer_than_any_upload_measured_starts_where_its_own_upload_lands(
        fixed_s: float, per_item_s: float) -> None:
    """rrt_city 0021, 0042, 0083 and 0088 (bench seed 0): each upload takes a fixed part and
    a part per item, and a replan with more items than the uploads measured so far started
    its mission at the lead the shorter uploads had measured. The upload landed after the
    aircraft had passed that first waypoint, AUTO turned it back to it, and the loop, blown
    downwind, went into the known block just passed. The lead now bounds the plan's own
    upload (`upload_bound_s`, made again for the item count the plan has)."""
    b = create_behaviour(GcsConfig(behaviour="rrt", gains={"seed": 3}))
    assert isinstance(b, RRTBehaviour)
    b.mission_downloaded([home_item(), waypoint_item(600.0, 0.0)])
    t, north = 1.0, 0.0

    def fly(until_s: float) -> None:
        nonlocal t, north
        while t < until_s:
            t, north = t + 1.0 / 3.0, north + 13.0 / 3.0
            b.observe_distance(_reading(t, north, 0.0, 0.0, None))

    b.observe_distance(_reading(t, north, 0.0, 0.0, None))
    first = b.take_mission()
    assert first is not None
    fly(t + fixed_s + per_item_s * len(first))
    b.mission_result(None)
    fly(t + 0.1)
    t, north = t + 1.0 / 3.0, north + 13.0 / 3.0
    b.observe_distance(_reading(t, north, 0.0, 0.0, 140.0))  # a wall 140 m ahead
    plan = b.take_mission()
    assert plan is not None and len(plan) > len(first)
    lands_s = fixed_s + per_item_s * len(plan)
    ahead_m = item_ne(plan[1])[0] - north
    assert ahead_m >= 13.0 * lands_s  # the first waypoint is still ahead when it lands
    assert ahead_m <= 0.5 * (140.0 - 12.0 - 4.0) + 1.0  # and before half the way to the wall


def _plan_tiers(b: RRTBehaviour) -> list[str]:
    """The tier of each plan the behaviour queued, in order, from its plan events."""
    kinds = {"a priori": "a priori", "local": "local", "reactive": "reactive",
             "global": "global"}
    return [next(v for k, v in kinds.items() if str(e["detail"]).startswith(k))
            for e in b.events if e["kind"] == "plan"]


def _rrt_city_in_process(block_north_m: float, serial_uploads: bool = True
                         ) -> tuple[Any, RRTBehaviour]:
    scenario = load_flight_scenario(ROOT / "examples/rrt_city.toml")
    block, building = scenario.obstacles[:2]
    scenario = dataclasses.replace(scenario, obstacles=[
        dataclasses.replace(block, north_m=block_north_m), building])
    assert scenario.gcs is not None
    b = create_behaviour(GcsConfig(behaviour="rrt", gains=scenario.gcs.gains))
    assert isinstance(b, RRTBehaviour)
    b.use_prior_map(prior_map(scenario))
    return fly_laser_behaviour(scenario, b, upload_delay_s=1.0,
                               serial_uploads=serial_uploads), b


@pytest.mark.parametrize("serial_uploads", [False, True])
def test_rrt_city_with_the_block_at_280_m_passes_the_hidden_building_in_process(
        serial_uploads: bool) -> None:
    """Before the fix, with every plan landing 1 s after it was made, this flight collided at
    t = 57.5 s: twice a reactive manoeuvre was released at once, the "back onto the path"
    local plan failed on a clear path, and a global replan overrode the manoeuvre. With the
    daemon's one upload at a time it went local -> reactive -> global twice and got through."""
    flight, b = _rrt_city_in_process(280.0, serial_uploads)
    assert flight.collided is False and flight.min_clearance_m > 5.0
    assert flight.flown_s == pytest.approx(110.0, abs=0.1)
    assert 1 in flight.seen_obstacles  # the hidden building was seen and avoided
    assert not any(e["kind"] == "local_failed" for e in b.events)


def test_rrt_city_hidden_building_is_passed_without_tier_churn_in_process() -> None:
    """Churn: with the block at 220 m the old rules handed over local -> reactive -> global
    as more of the wall was seen; now each new plan comes from the local tier."""
    flight, b = _rrt_city_in_process(220.0)
    assert flight.collided is False and flight.min_clearance_m > 5.0
    tiers = _plan_tiers(b)
    assert tiers[0] == "a priori" and tiers[1] == "local"
    assert set(tiers[1:]) == {"local"}  # every replan by the local tier: no hand-over
    fields: Any = b.report()["report_fields"]
    assert fields["tier_handovers"] == 0


@pytest.mark.parametrize("depth_m", [0.0, 20.0])
def test_a_popup_extends_behind_its_return_along_the_beam(depth_m: float) -> None:
    """A single beam sees the near face only: the pop-up is solid `popup_depth_m` behind it."""
    b = _rrt_after_a_priori(popup_depth_m=depth_m)
    yaw = math.radians(30.0)
    b.observe_distance(_reading(4.0, 30.0, 0.0, yaw, 100.0))
    assert len(b.popups) == 1
    hit = np.array([30.0 + 100.0 * math.cos(yaw), 100.0 * math.sin(yaw)])
    beam = np.array([math.cos(yaw), math.sin(yaw)])
    side = np.array([-beam[1], beam[0]])
    world = ObstacleMap(tuple(b.popups), (-1e3, 1e3, -1e3, 1e3))
    along = np.array([hit + t * beam for t in np.linspace(-10.0, 40.0, 501)])
    inside = world.clearance_m(along) <= 0.0
    t_in = np.linspace(-10.0, 40.0, 501)[inside]
    assert t_in.min() == pytest.approx(-4.0, abs=0.11)  # the radius in front of the return
    assert t_in.max() == pytest.approx(depth_m + 4.0, abs=0.11)  # and the depth behind it
    assert world.clearance_m((hit + 6.0 * side)[None, :])[0] == pytest.approx(2.0, abs=1e-6)


def test_in_process_flight_refuses_bad_upload_timing_by_name() -> None:
    scenario = load_flight_scenario(ROOT / "examples/rrt_city.toml")
    b = create_behaviour(GcsConfig(behaviour="rrt", gains={}))
    assert isinstance(b, RRTBehaviour)
    with pytest.raises(ValueError, match="upload_delay_s"):
        fly_laser_behaviour(scenario, b, upload_delay_s=float("nan"))
    with pytest.raises(ValueError, match="upload_s_per_item"):
        fly_laser_behaviour(scenario, b, upload_s_per_item=-0.1)
    with pytest.raises(ValueError, match="no \\[laser\\]"):
        fly_laser_behaviour(dataclasses.replace(scenario, laser=None), b)


def test_scanning_orbit_scans_before_a_corner_transition() -> None:
    """Theorem 2.2.1 covers straight legs: before the transition circle of a corner the
    aircraft orbits the last (scanned) circle of the old leg and sweeps the new heading."""
    b = _scanning(turn_radius_m=30.0, max_deviation_deg=50.0, circles_ahead=2)
    b.mission_downloaded([home_item(), waypoint_item(400.0, 0.0), waypoint_item(400.0, 400.0)])
    b.observe_distance(_reading(1.0, 5.0, 0.0, 0.0, None))
    assert b.take_mission() is not None
    corner = b._corners[0]
    t = 1.0
    queued = None
    for arc in b._arcs[b._arc_index:corner + 1]:
        end = np.array(arc.end_ne)
        heading = arc.start_heading_rad + arc.circle.direction * arc.sweep_rad
        pos = end + np.array([math.cos(heading), math.sin(heading)])
        t += 2.0
        b.observe_distance(_reading(t, pos[0], pos[1], heading, None))
        queued = b.take_mission()
        if queued is not None:
            break
    assert queued is not None and queued[1].command == mavlink2.MAV_CMD_NAV_LOITER_UNLIM
    assert b._arc_index >= corner - 1
    assert any(e["kind"] == "corner_scan" for e in b.events)


def _on_arc(arc: Any, fraction: float) -> np.ndarray:
    """The point `fraction` along a scan arc."""
    c0 = arc.circle.centre
    b0 = math.atan2(arc.start_ne[1] - c0[1], arc.start_ne[0] - c0[0])
    b = b0 + arc.circle.direction * fraction * arc.sweep_rad
    out: np.ndarray = c0 + 30.0 * np.array([math.cos(b), math.sin(b)])
    return out


def test_a_return_inside_the_next_circle_far_from_the_path_orbits_before_entering_it() -> None:
    """Seed 1016 of the sweep: a building inside a circle, far from the 2 psi_m arc the path
    flies but on the 360 deg an orbit flies. The circles are the escape routes (seed 2.2.1):
    the aircraft must not enter one that is not free, it orbits the (free) one it is on."""
    b = _scanning(turn_radius_m=30.0, max_deviation_deg=50.0, circles_ahead=2)
    b.mission_downloaded([home_item(), waypoint_item(600.0, 0.0)])
    b.observe_distance(_reading(1.0, 5.0, 0.0, 0.0, None))
    assert b.take_mission() is not None
    k = b._arc_index
    current, nxt = b._arcs[k], b._arcs[k + 1]
    pos = _on_arc(current, 0.5)
    # The point of the next circle farthest from the waypoint path (east = 0).
    side = np.sign(nxt.circle.east_m)
    target = nxt.circle.centre + np.array([0.0, side * 30.0])
    assert circle_clearance_m(nxt.circle, 30.0, target[None, :]) < 1e-9
    assert b.last_pose is not None
    assert distance_to_polyline_m(target[None, :], b._remaining_path(b.last_pose))[0] > \
        b.threat_clearance_m  # no threat to the path: only the whole-circle rule sees it
    aim = target - pos
    b.observe_distance(_reading(2.0, pos[0], pos[1], math.atan2(aim[1], aim[0]),
                                float(np.hypot(*aim))))
    items = b.take_mission()
    assert items is not None and items[1].command == mavlink2.MAV_CMD_NAV_LOITER_UNLIM
    assert np.allclose(np.array(item_ne(items[1])), current.circle.centre, atol=0.05)
    assert any(e["kind"] == "circle_blocked" for e in b.events)


def test_an_escape_leaves_only_onto_circles_free_of_every_return() -> None:
    """After the orbit, a heading can be free in the +/- psi_m window of
    `choose_escape_heading` while a return lies on the new leg's next circle (seen at a wide
    angle): that leg is no escape, so the next free heading is taken."""
    def fly(extra: tuple[np.ndarray, float, float] | None) -> tuple[ScanningBehaviour, Any]:
        """Detection, orbit and escape; `extra` (position, heading, range): one more return
        at the first step of the orbit."""
        b = _scanning(turn_radius_m=30.0, max_deviation_deg=50.0, circles_ahead=2)
        b.mission_downloaded([home_item(), waypoint_item(600.0, 0.0)])
        b.observe_distance(_reading(1.0, 5.0, 0.0, 0.0, None))
        b.take_mission()
        arc = b._arcs[b._arc_index]
        pos = _on_arc(arc, 0.5)
        target = b._path_ne[np.argmin(np.abs(np.hypot(*(b._path_ne - pos).T) - 100.0))]
        aim = target - pos
        b.observe_distance(_reading(2.0, pos[0], pos[1], math.atan2(aim[1], aim[0]),
                                    float(np.hypot(*aim))))
        assert b.state == "orbit" and b._orbit is not None
        circle, direction = b._orbit, b._orbit.direction
        b0 = math.atan2(pos[1] - circle.east_m, pos[0] - circle.north_m)
        t, items = 2.0, None
        for step in range(1, 120):
            t += 0.33
            bearing = b0 + direction * step * math.radians(9.0)
            p = circle.centre + 30.0 * np.array([math.cos(bearing), math.sin(bearing)])
            h = bearing + direction * 0.5 * math.pi
            rng = None
            if extra is not None and step == 1:
                p, h, rng = extra
            b.observe_distance(_reading(t, p[0], p[1], h, rng))
            items = b.take_mission()
            if items is not None and b.state == "follow":
                break
        return b, items

    plain, items = fly(None)
    assert items is not None and plain.escapes == 1
    orbit = plain._orbit
    assert orbit is not None
    # A point within the threat clearance (12 m) of one of the escape's first n = 2 new
    # circles that `choose_escape_heading` does not count against the goal's heading (north):
    # seen from the orbit along a forward tangent either more than psi_m off north, or beyond
    # the theorem's range sqrt(c^2 + 2Rc) = 126.2 m that a heading must be clear to.
    best = None
    for blocked, radius in itertools.product((plain._arcs[1].circle, plain._arcs[2].circle),
                                             (30.0, 36.0, 40.0, 24.0, 20.0)):
        for phi in np.linspace(-math.pi, math.pi, 721):
            q = blocked.centre + radius * np.array([math.cos(phi), math.sin(phi)])
            rel = q - orbit.centre
            d = float(np.hypot(*rel))
            if circle_clearance_m(orbit, 30.0, q[None, :]) < 12.5:
                continue
            # The aircraft at bearing beta (heading beta + dir * 90 deg) aims at q.
            beta = math.atan2(rel[1], rel[0]) - orbit.direction * math.acos(30.0 / d)
            origin = orbit.centre + 30.0 * np.array([math.cos(beta), math.sin(beta)])
            h = beta + orbit.direction * 0.5 * math.pi
            rng = float(np.hypot(*(q - origin)))
            off = abs(math.remainder(h, 2.0 * math.pi))
            if rng < 148.0 and (off > math.radians(55.0) or rng > 128.0):
                best = (blocked, origin, h, rng)
                break
        if best is not None:
            break
    assert best is not None
    blocked = best[0]
    b, items = fly((best[1], best[2], best[3]))
    assert items is not None and b.escapes == 1
    pts = b.memory.points_ne()  # type: ignore[union-attr]
    for arc in b._arcs[1:3]:
        assert circle_clearance_m(arc.circle, 30.0, pts) >= b.threat_clearance_m
    assert not any(np.allclose(a.circle.centre, blocked.centre, atol=1.0) for a in b._arcs[1:3])


def test_city_laser_meets_the_vertical_assumption_and_a_roof_in_the_band_withdraws_it() -> None:
    scenario = load_flight_scenario(ROOT / "examples/city_laser.toml")
    assert scenario.gcs is not None
    b = create_behaviour(GcsConfig(behaviour="scanning", gains=scenario.gcs.gains))
    assert isinstance(b, ScanningBehaviour)
    b.use_prior_map(prior_map(scenario))
    g: dict[str, Any] = b.guarantee
    v = g["vertical"]
    assert g["holds"] is True and v["verified"] is True and v["violations"] == []
    low, high = v["band_m"]
    # roof_margin_m is the clearance a run must keep (6 m, half the 12 m threat clearance):
    # a roof below the band passes under the wing-span sphere (1.5 m) at least that far even
    # 1 m below the flight level; 1 m margin (31.5 m) let roofs of 28-31.5 m pass at 2-5 m.
    required = required_clearance_m(scenario)
    assert required == 6.0
    assert low == pytest.approx(35.0 - 1.5 - 1.0 - required)
    assert high == pytest.approx(35.0 + 150.0 * math.sin(math.radians(1.0)) + 1.0 + required)
    assert "no obstacle top between" in g["statement"]
    # The same city generated without the band has roofs in it: the guarantee is withdrawn.
    bare = dataclasses.replace(scenario, city=dataclasses.replace(
        scenario.city, no_roof_from_m=0.0, no_roof_to_m=0.0, seed=3))
    tops = np.array([o.height_m for o in generate_city(bare.city.to_spec())])
    inside = tops_in_band(tops, (low, high))
    assert inside
    b.use_prior_map(prior_map(bare))
    g = dict(b.guarantee)
    assert g["holds"] is False and g["vertical"]["verified"] is False
    assert len(g["vertical"]["violations"]) == len(inside)
    assert any("vertical assumption fails" in f for f in g["failures"])
    assert g["statement"].startswith("no detection guarantee")


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10_000), low=st.floats(10.0, 50.0), width=st.floats(0.5, 15.0))
def test_city_generator_leaves_no_roof_in_the_band(seed: int, low: float, width: float) -> None:
    scenario = load_flight_scenario(ROOT / "examples/city_laser.toml")
    city = dataclasses.replace(scenario.city, seed=seed, no_roof_from_m=low,
                               no_roof_to_m=low + width)
    tops = np.array([o.height_m for o in generate_city(city.to_spec())])
    assert tops_in_band(tops, (low, low + width)) == []
    bare = dataclasses.replace(city, no_roof_from_m=0.0, no_roof_to_m=0.0)
    spec = dataclasses.replace(bare.to_spec())
    # Without a band the city is the one it always was (other scenarios rely on that).
    assert [o.height_m for o in generate_city(spec)] == [
        o.height_m for o in generate_city(dataclasses.replace(spec, no_roof_to_m=-1.0))]


@pytest.mark.parametrize("depth_m", [0.0, 20.0])
def test_a_scanning_threat_counts_the_solid_behind_a_return_along_the_beam(
        depth_m: float) -> None:
    """Variant 1 of bench/laser_safety.py on city_laser: a building's near face returned
    points 14 m from the scanning path (no threat by the 12 m clearance) while the path
    crossed the building's unseen body behind the face. With return_depth_m the return is
    solid behind it along the beam, so the same reading is a threat and the aircraft orbits;
    with no depth (the old rule) it flies on."""
    b = _scanning(turn_radius_m=30.0, max_deviation_deg=50.0, circles_ahead=2,
                  return_depth_m=depth_m)
    b.mission_downloaded([home_item(), waypoint_item(600.0, 0.0)])
    b.observe_distance(_reading(1.0, 5.0, 0.0, 0.0, None))
    assert b.take_mission() is not None
    arc = b._arcs[b._arc_index]
    pos = _on_arc(arc, 0.5)
    assert b.last_pose is not None
    path = b._remaining_path(b.last_pose)
    # A face point 100-140 m ahead, 13-15 m from the path, whose 20 m behind it along the
    # beam from `pos` comes within 8 m of the path.
    found = None
    for north in np.arange(pos[0] + 100.0, pos[0] + 140.0, 1.0):
        for east in np.arange(-40.0, 40.0, 0.5):
            q = np.array([north, east])
            if not 13.0 <= distance_to_polyline_m(q[None, :], path)[0] <= 15.0:
                continue
            beam = (q - pos) / float(np.hypot(*(q - pos)))
            behind = q + np.linspace(4.0, 20.0, 5)[:, None] * beam
            if np.min(distance_to_polyline_m(behind, path)) < 8.0:
                found = q
                break
        if found is not None:
            break
    assert found is not None
    aim = found - pos
    b.observe_distance(_reading(2.0, pos[0], pos[1], math.atan2(aim[1], aim[0]),
                                float(np.hypot(*aim))))
    items = b.take_mission()
    if depth_m > 0.0:
        assert b.state == "orbit" and any(e["kind"] == "detection" for e in b.events)
        assert items is not None and items[1].command == mavlink2.MAV_CMD_NAV_LOITER_UNLIM
    else:
        assert b.state == "follow" and items is None


def test_a_negative_return_depth_is_refused_by_name() -> None:
    with pytest.raises(ValueError, match="return_depth_m"):
        _scanning(return_depth_m=-1.0)


def _windy_reading(t_s: float, north_m: float, yaw_rad: float, wind_ne: tuple[float, float],
                   airspeed_mps: float | None = 13.0) -> DistanceObservation:
    """A no-return reading whose GPS velocity is the air velocity plus the wind, with
    VFR_HUD's airspeed (none: no VFR_HUD)."""
    va = 13.0 if airspeed_mps is None else airspeed_mps
    lat, lon, _ = geodetic_from_ned(HOME, north_m, 0.0, -ALT_M)
    t_ms = round(t_s * 1000)
    v = (va * math.cos(yaw_rad) + wind_ne[0], va * math.sin(yaw_rad) + wind_ne[1], 0.0)
    pos = PositionSample(t_ms, math.degrees(lat), math.degrees(lon), HOME.alt_m + ALT_M, ALT_M,
                         v, yaw_rad)
    att = AttitudeSample(t_ms, 0.0, 0.0, yaw_rad, 0.0, 0.0, 0.0)
    air = None if airspeed_mps is None else AirDataSample(t_ms, va, math.hypot(v[0], v[1]),
                                                          0.0, 50, ALT_M)
    return DistanceObservation(t_s, None, 0.2, 150.0, 0,
                               Telemetry(1, t_ms, attitude=att, position=pos, air_data=air))


def test_the_planning_radius_is_sized_for_the_wind_the_telemetry_shows() -> None:
    # 8 m/s from the east: the turn radius grows to 1.25 (13 + 8)^2 / (g tan 40 deg).
    b = _reactive()
    b.mission_downloaded([home_item(), waypoint_item(1200.0, 0.0)])
    for k in range(30):
        b.observe_distance(_windy_reading(0.1 * k, 1.3 * k, 0.3, (0.0, -8.0)))
    expected = WindTurnSizing(30.0, math.radians(40.0), 1.25).radius_m(13.0, 8.0)
    assert b.planning_radius_m() == pytest.approx(expected, rel=1e-6)
    fields = b.report()["report_fields"]
    assert fields["wind_estimate_ne_mps"] == pytest.approx([0.0, -8.0], abs=1e-3)
    # Without VFR_HUD there is no airspeed and no estimate: the configured radius stands.
    quiet = _reactive()
    quiet.mission_downloaded([home_item(), waypoint_item(1200.0, 0.0)])
    quiet.observe_distance(_windy_reading(0.0, 0.0, 0.3, (0.0, -8.0), airspeed_mps=None))
    assert quiet.planning_radius_m() == 30.0


def test_the_scanning_radius_grows_with_the_wind_only_as_far_as_the_guarantee_holds() -> None:
    b = create_behaviour(GcsConfig(behaviour="scanning", gains={
        "turn_radius_m": 30.0, "max_deviation_deg": 50.0, "circles_ahead": 2,
        "laser_range_m": 150.0}))
    assert isinstance(b, ScanningBehaviour)
    b.mission_downloaded([home_item(), waypoint_item(600.0, 0.0)])
    b.observe_distance(_windy_reading(0.0, 0.0, 0.0, (0.0, -8.0)))
    fields = b.report()["report_fields"]
    cap = guaranteed_radius_m(math.radians(50.0), 2, 150.0)
    assert fields["turn_radius_m"] == pytest.approx(cap)  # 35.7 m; the wind wants 67 m
    assert fields["detection_guarantee"]["holds"] is True
    kinds = [e["kind"] for e in fields["planner_events"]]
    assert "wind_beyond_scanning_envelope" in kinds
    plan = b.take_mission()
    assert plan is not None
    loiters = [i for i in plan if i.command == mavlink2.MAV_CMD_NAV_LOITER_TURNS]
    assert loiters and all(abs(abs(i.param3) - cap) < 1e-3 for i in loiters)
