"""The avoidance behaviours (gcs.behaviours.avoidance) and their vision front end.

Three levels: the gains mapping (refused at configuration, by name); the behaviour driven
directly with frames rendered by the SITL renderer from a kinematic aircraft (fallbacks,
flicker, never a NaN setpoint, the OOSM-EKF tracks against truth); and whole flights with
the daemon's Pipeline in the loop (flighttest.flight_harness: 6-DOF, delayed video, gusts).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from flighttest.flight_harness import fly_in_process
from flighttest.scenario import load_flight_scenario
from gcs.behaviours import BehaviourInputs, create_behaviour
from gcs.behaviours.avoidance_gains import AvoidanceGains
from gcs.behaviours.edge_avoidance import SingleObstacleBehaviour
from gcs.behaviours.obstacle_tracks import (
    FrameObstacle,
    ObstacleTracker,
    TrackerConfig,
    frame_obstacles,
    ray_circle_depth_m,
)
from gcs.behaviours.vision_avoidance import VisionAvoidance
from gcs.config_schema import GcsConfig
from gcs.link import AttitudeLimits
from gcs.vehicle_state import AirDataSample, AttitudeSample, PositionSample, Telemetry
from gcs.video_receiver import CapturePosition, ReceivedFrame
from sitl.render import CameraRenderer, RenderOptions
from sitl.world import Cylinder, World
from tests.gcs.post_sightings import fly_frames, fly_past_posts, merged_patch, post_patch
from vision.camera import CameraSpec
from vision.frames import quaternion_from_euler, wrap_pi
from vision.geodesy import GeodeticOrigin, geodetic_from_ned
from vision.messages import InertialSample

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
SPEC = CameraSpec(160, 120, math.radians(60.0), 0.0, 0.0)
GAINS = {"width_px": 160.0, "height_px": 120.0, "hfov_deg": 60.0, "obstacle_radius_m": 5.0}
ORIGIN = GeodeticOrigin(math.radians(-35.36), math.radians(149.16), 0.0)
LIMITS = AttitudeLimits(math.radians(45.0), math.radians(20.0), math.radians(-25.0))


# -- configuration -------------------------------------------------------------------------


def test_unknown_gain_is_refused_by_name() -> None:
    with pytest.raises(ValueError, match=r"gcs\.gains\.k_per_sec: unknown avoidance gain"):
        AvoidanceGains({"k_per_sec": 1.0})


def test_edge_bearing_outside_the_half_view_is_refused() -> None:
    with pytest.raises(ValueError, match=r"edge_bearing_deg.*inside the half view"):
        AvoidanceGains({"hfov_deg": 40.0, "edge_bearing_deg": 25.0})


def test_k1_breaking_constraint_3_22_is_refused() -> None:
    # cos(40 deg) + 0.1 * 50 / 20 = 1.016 >= 1
    with pytest.raises(ValueError, match=r"3\.22"):
        AvoidanceGains({"k1_per_s": 0.1})
    AvoidanceGains({"k1_per_s": 0.001})
    AvoidanceGains({"k1_per_s": 0.01})
    AvoidanceGains({"k1_per_s": 0.02})


@pytest.mark.parametrize("gain", ["k_per_s", "roll_limit_deg", "engage_range_m", "ttc_s",
                                  "obstacle_radius_m", "k3_per_s"])
def test_non_positive_gains_are_refused_naming_the_law(gain: str) -> None:
    with pytest.raises(ValueError, match=r"gcs\.gains"):
        AvoidanceGains({gain: 0.0})


def test_non_integer_image_size_is_refused() -> None:
    with pytest.raises(ValueError, match=r"gcs\.gains\.width_px"):
        AvoidanceGains({"width_px": 320.5})


@pytest.mark.parametrize("name", ["single_obstacle", "two_obstacles", "avoid_2d", "avoid_3d"])
def test_behaviours_are_registered_and_refuse_steps(name: str) -> None:
    behaviour = create_behaviour(GcsConfig(behaviour=name, gains=dict(GAINS)))
    assert behaviour.name == name
    from gcs.config_schema import GcsStepConfig

    with pytest.raises(ValueError, match="takes no steps"):
        create_behaviour(GcsConfig(behaviour=name, steps=[GcsStepConfig(hold_s=1.0)]))


# -- vision front end ----------------------------------------------------------------------


def _tangent_bearings(north: float, east: float, yaw: float, cyl: Cylinder) -> tuple[float, float]:
    dn, de = cyl.north_m - north, cyl.east_m - east
    rng = math.hypot(dn, de)
    centre = wrap_pi(math.atan2(de, dn) - yaw)
    half = math.asin(cyl.radius_m / rng)
    return centre - half, centre + half


@pytest.mark.parametrize("roll_deg", [0.0, 20.0, -30.0])
def test_frame_edges_match_the_true_tangent_bearings(roll_deg: float) -> None:
    cyl = Cylinder(60.0, 4.0, 5.0, 80.0)
    renderer = CameraRenderer(World(obstacles=(cyl,)), SPEC)
    roll = math.radians(roll_deg)
    frame = renderer.render(np.array([0.0, 0.0, -40.0]), roll, 0.02, 0.05, with_mask=False)
    obstacles = frame_obstacles(SPEC, frame.image_bgr, 1.0, roll, 0.02, 40.0)
    assert len(obstacles) == 1
    left, right = _tangent_bearings(0.0, 0.0, 0.05, cyl)
    pixel = SPEC.hfov_rad / SPEC.width_px
    assert obstacles[0].left_rad == pytest.approx(left, abs=1.5 * pixel)
    assert obstacles[0].right_rad == pytest.approx(right, abs=1.5 * pixel)
    assert not (obstacles[0].left_clipped or obstacles[0].right_clipped)
    # 80 m tall from the ground, seen from 40 m at 60 m: top and bottom leave the image
    assert obstacles[0].top_clipped and obstacles[0].bottom_clipped


def test_a_frame_of_the_wrong_size_is_refused() -> None:
    with pytest.raises(ValueError, match="160x120"):
        frame_obstacles(SPEC, np.zeros((240, 320, 3), np.uint8), 0.0, 0.0, 0.0, 40.0)


def test_ray_circle_depth_is_the_distance_to_the_surface() -> None:
    depth = ray_circle_depth_m(np.array([0.0, 0.5, -0.5]), 50.0, 0.0, 5.0)
    assert depth[0] == pytest.approx(45.0)
    assert math.isinf(depth[1]) and math.isinf(depth[2])


# -- the behaviour driven with rendered frames ----------------------------------------------


@dataclasses.dataclass
class _Kinematic:
    """A coordinated-turn aircraft at constant airspeed and altitude, flying the behaviour's
    roll (or straight when the mission has the aircraft)."""

    north_m: float = 0.0
    east_m: float = 0.0
    yaw_rad: float = 0.0
    roll_rad: float = 0.0
    airspeed_mps: float = 22.0
    altitude_m: float = 40.0

    def step(self, roll_cmd: float | None, dt: float) -> None:
        target = 0.0 if roll_cmd is None else roll_cmd
        self.roll_rad += (target - self.roll_rad) * min(dt / 0.3, 1.0)
        self.yaw_rad = wrap_pi(self.yaw_rad + 9.80665 / self.airspeed_mps
                               * math.tan(self.roll_rad) * dt)
        self.north_m += self.airspeed_mps * math.cos(self.yaw_rad) * dt
        self.east_m += self.airspeed_mps * math.sin(self.yaw_rad) * dt

    def inputs(self, time_s: float) -> BehaviourInputs:
        ms = round(time_s * 1000.0)
        lat, lon, _ = geodetic_from_ned(ORIGIN, self.north_m, self.east_m, -self.altitude_m)
        v = (self.airspeed_mps * math.cos(self.yaw_rad), self.airspeed_mps *
             math.sin(self.yaw_rad), 0.0)
        tel = Telemetry(
            1, ms, attitude=AttitudeSample(ms, self.roll_rad, 0.0, self.yaw_rad, 0.0, 0.0, 0.0),
            position=PositionSample(ms, math.degrees(lat), math.degrees(lon), self.altitude_m,
                                    self.altitude_m, v, self.yaw_rad),
            air_data=AirDataSample(ms, self.airspeed_mps, self.airspeed_mps, 0.0, 50,
                                   self.altitude_m))
        return BehaviourInputs(time_s, tel, None, LIMITS)

    def frame(self, image: np.ndarray, time_s: float, index: int) -> ReceivedFrame:
        lat, lon, alt = geodetic_from_ned(ORIGIN, self.north_m, self.east_m, -self.altitude_m)
        return ReceivedFrame(1, 100, 1, index, round(time_s * 1000.0),
                             CapturePosition(lat, lon, alt, self.altitude_m),
                             quaternion_from_euler(self.roll_rad, 0.0, self.yaw_rad),
                             image, b"", time_s)


def _fly(behaviour: VisionAvoidance, world: World, duration_s: float,
         delay_s: float = 0.33, drop: list[bool] | None = None,
         image_override: np.ndarray | None = None,
         track: list[tuple[float, float]] | None = None) -> tuple[_Kinematic, list[float], list[
             tuple[float, float]]]:
    """Closed loop: aircraft, renderer (15 fps, delayed), behaviour at 50 Hz; `track`, if
    given, receives the aircraft's (north, east) every step."""
    ac = _Kinematic()
    renderer = CameraRenderer(world, SPEC, RenderOptions(noise_std=2.0, seed=1))
    queue: list[tuple[float, ReceivedFrame]] = []
    clearances: list[float] = []
    setpoints: list[tuple[float, float]] = []
    dt, frame_dt, next_frame = 0.02, 1.0 / 15.0, 0.0
    index = 0
    for k in range(round(duration_s / dt)):
        t = k * dt
        if t + 1e-9 >= next_frame:
            next_frame += frame_dt
            if drop is None or not drop[index % len(drop)]:
                image = image_override if image_override is not None else renderer.render(
                    np.array([ac.north_m, ac.east_m, -ac.altitude_m]), ac.roll_rad, 0.0,
                    ac.yaw_rad, with_mask=False).image_bgr
                queue.append((t + delay_s, ac.frame(image, t, index)))
            index += 1
        while queue and queue[0][0] <= t + 1e-9:
            behaviour.observe_raw_frame(queue.pop(0)[1])
        inputs = ac.inputs(t)
        sp = behaviour.step(inputs) if behaviour.wants_command(inputs) else None
        if sp is not None:
            assert math.isfinite(sp.roll_rad) and math.isfinite(sp.pitch_rad)
            assert abs(sp.roll_rad) < math.pi / 2 and abs(sp.pitch_rad) < math.pi / 2
            setpoints.append((sp.roll_rad, sp.pitch_rad))
        ac.step(None if sp is None else sp.roll_rad, dt)
        if track is not None:
            track.append((ac.north_m, ac.east_m))
        clearances.append(float(world.clearance_m(
            np.array([ac.north_m, ac.east_m, -ac.altitude_m]))[0]))
    return ac, clearances, setpoints


def _single(**gains: float) -> SingleObstacleBehaviour:
    b = create_behaviour(GcsConfig(behaviour="single_obstacle", gains={**GAINS, **gains}))
    assert isinstance(b, SingleObstacleBehaviour)
    return b


def test_single_obstacle_on_the_path_is_avoided_with_the_margin_and_handed_back() -> None:
    world = World(obstacles=(Cylinder(150.0, 1.0, 5.0, 80.0),))
    behaviour = _single(safety_margin_m=8.0)
    ac, clearances, setpoints = _fly(behaviour, world, 12.0)
    assert setpoints, "the behaviour never took command"
    assert min(clearances) > 0.5 * 8.0
    events = behaviour.report()["avoidance_events"]
    assert isinstance(events, list) and len(events) >= 1
    assert events[0]["end_reason"] == "passed the obstacle"
    assert ac.north_m > 200.0  # past it


def test_avoid_2d_flies_the_gap_beside_an_obstacle_on_the_path() -> None:
    world = World(obstacles=(Cylinder(150.0, 2.0, 5.0, 80.0),))
    behaviour = create_behaviour(GcsConfig(behaviour="avoid_2d", gains=dict(GAINS)))
    assert isinstance(behaviour, VisionAvoidance)
    ac, clearances, setpoints = _fly(behaviour, world, 10.0)
    assert setpoints, "Algorithm 1 never found the path blocked"
    assert min(clearances) > 3.0
    assert ac.north_m > 170.0


def test_obstacle_off_the_path_never_takes_command() -> None:
    world = World(obstacles=(Cylinder(150.0, 45.0, 5.0, 80.0),))
    behaviour = _single()
    _, _, setpoints = _fly(behaviour, world, 8.0)
    assert setpoints == []


def test_oosm_track_range_and_bearing_match_truth_within_the_engage_range() -> None:
    cyl = Cylinder(200.0, 3.0, 5.0, 80.0)
    behaviour = _single(engage_range_m=1.0, ttc_s=0.01)  # watch only: never engages
    ac = _Kinematic()
    _fly(behaviour, World(obstacles=(cyl,)), 6.0)
    est = np.asarray(behaviour.estimate_log)
    assert est.size
    # The straight flight's truth at each estimate time.
    north = 22.0 * est[:, 0]
    true_range = np.hypot(cyl.north_m - north, cyl.east_m - ac.east_m)
    true_bearing = np.arctan2(cyl.east_m - ac.east_m, cyl.north_m - north)
    near = true_range < 100.0
    assert np.count_nonzero(near) > 20
    assert np.sqrt(np.mean((est[near, 1] - true_range[near]) ** 2)) < 4.0
    assert np.sqrt(np.mean((est[near, 2] - true_bearing[near]) ** 2)) < 0.02


@pytest.mark.parametrize("foot_range", [0.0, 1.0])
def test_two_posts_in_one_patch_are_ranged_at_the_nearer_post_s_foot(foot_range: float) -> None:
    # Two posts nearly in line segment as one patch as wide as both (two_obstacles sweep
    # runs 003, 005): its width gives a range 60 % of the nearer post's. Its lowest point is
    # the nearer post's foot, whose depression below the horizontal gives the range without
    # the width; the track follows the nearer post, at its bearing, only with the foot.
    near, far = Cylinder(200.0, 3.0, 5.0, 80.0), Cylinder(240.0, -3.0, 5.0, 80.0)
    behaviour = _single(engage_range_m=1.0, ttc_s=0.01, foot_range=foot_range)
    _fly(behaviour, World(obstacles=(near, far)), 4.0)
    est = np.asarray(behaviour.estimate_log)
    late = est[est[:, 0] > 1.5]
    assert len(late) > 50
    north = 22.0 * late[:, 0]
    true_range = np.hypot(near.north_m - north, near.east_m)
    true_bearing = np.arctan2(near.east_m, near.north_m - north)
    range_rmse = float(np.sqrt(np.mean((late[:, 1] - true_range) ** 2)))
    bearing_rmse = float(np.sqrt(np.mean((late[:, 2] - true_bearing) ** 2)))
    if foot_range:
        assert range_rmse < 8.0 and bearing_rmse < 0.01
        assert behaviour.tracker.outcomes.get("merged_patch", 0) > 20
    else:
        assert range_rmse > 25.0  # the width's range: the union patch class


@pytest.mark.parametrize("mirror", [1.0, -1.0])
def test_a_post_with_a_neighbour_too_close_across_the_course_is_passed_away_from_it(
        mirror: float) -> None:
    # Sweep run 025 (single_obstacles, 96 s): the nearer of two posts 13 m apart across the
    # course (3 m between the surfaces) and 30 m along it was passed on the side of the
    # smaller turn, toward the other, at 27 m/s: the other then stood on the nose inside
    # the turn radius (1.2 m). Both are gone round on the side away from the neighbour.
    near = Cylinder(200.0, mirror * 3.0, 5.0, 80.0)
    neighbour = Cylinder(230.0, -mirror * 10.0, 5.0, 80.0)
    track: list[tuple[float, float]] = []
    _, clearances, _ = _fly(_single(), World(obstacles=(near, neighbour)), 16.0, track=track)
    abeam_east = next(e for n, e in track if n >= near.north_m)
    assert mirror * (abeam_east - near.east_m) > near.radius_m + 8.0  # on its far side
    assert min(clearances) > 10.0


def test_obstacle_filling_the_view_gives_the_turn_and_climb_fallback() -> None:
    red = np.zeros((SPEC.height_px, SPEC.width_px, 3), np.uint8)
    red[:, :] = (30, 30, 200)  # BGR red, every pixel
    behaviour = _single(climb_pitch_deg=12.0, roll_limit_deg=40.0)
    _, _, setpoints = _fly(behaviour, World(), 2.0, image_override=red)
    assert setpoints
    roll, pitch = setpoints[-1]
    assert abs(roll) == pytest.approx(math.radians(40.0))
    assert pitch == pytest.approx(math.radians(12.0))
    assert behaviour.state.mode.value == "fills_view"


@settings(max_examples=4, deadline=None)
@given(st.lists(st.booleans(), min_size=3, max_size=12), st.floats(120.0, 200.0),
       st.floats(-6.0, 6.0))
def test_flickering_detections_never_give_nan_nor_a_collision(
        drops: list[bool], north: float, east: float) -> None:
    if all(drops):
        drops = [*drops, False]
    world = World(obstacles=(Cylinder(north, east, 5.0, 80.0),))
    behaviour = _single()
    _, clearances, _ = _fly(behaviour, world, 8.0, drop=drops)
    assert min(clearances) > 1.5


# -- flights with the daemon pipeline in the loop -------------------------------------------


def test_gcs_fly_single_obstacle_clears_it_and_reports_the_estimates(tmp_path: Path) -> None:
    """`gcs fly` as a subprocess: SITL process (6-DOF, camera, 0.33 s video, gusts) and the
    daemon over UDP loopback; the obstacle stands 250 m ahead (11 s at 22 m/s)."""
    import json
    import subprocess
    import sys

    text = (EXAMPLES / "single_obstacles.toml").read_text(encoding="utf-8")
    scenario = tmp_path / "single15.toml"
    scenario.write_text(text.replace("duration_s = 110", "duration_s = 15"), encoding="utf-8")
    out = tmp_path / "report"
    proc = subprocess.run([sys.executable, "-m", "gcs", "fly", "--scenario", str(scenario),
                           "--speedup", "2", "--report-dir", str(out)],
                          capture_output=True, text=True, timeout=170,
                          cwd=EXAMPLES.parent)
    assert proc.returncode == 0, proc.stderr[-3000:]
    rep = json.loads((out / "report.json").read_text())
    assert rep["collided"] is False
    assert rep["min_clearance_m"] > 4.0
    events = rep["avoidance_events"]
    assert len(events) >= 1 and events[0]["end_s"] > events[0]["start_s"]
    assert rep["setpoint_rate_hz"] is not None and rep["setpoint_rate_hz"] > 10.0
    assert rep["range_rmse_m"] is not None and rep["range_rmse_m"] < 8.0
    assert rep["bearing_rmse_rad"] is not None and rep["bearing_rmse_rad"] < 0.05
    kinds = [m["kind"] for m in rep["mode_switches"]]
    assert "confirmed" in kinds and "handback" in kinds
    for name in ("avoidance_track.png", "estimates.png", "altitude_profile.png"):
        assert (out / name).is_file()


def test_two_obstacles_flight_passes_between_the_posts(tmp_path: Path) -> None:
    scenario = load_flight_scenario(EXAMPLES / "two_obstacles.toml")
    result = fly_in_process(scenario, duration_s=16.5, report_dir=tmp_path)
    rep = result.report
    assert not rep["collided"]
    t = result.truth
    # Where the track crosses the line joining the posts it is between them.
    posts = [(o.north_m, o.east_m) for o in scenario.obstacles]
    (n1, e1), (n2, e2) = posts
    side = (t["north_m"] - n1) * (e2 - e1) - (t["east_m"] - e1) * (n2 - n1)
    crossing = np.nonzero(np.diff(np.sign(side)) != 0)[0]
    assert crossing.size >= 1
    k = crossing[0]
    along = ((t["north_m"][k] - n1) * (n2 - n1) + (t["east_m"][k] - e1) * (e2 - e1)) / (
        (n2 - n1) ** 2 + (e2 - e1) ** 2)
    assert 0.0 < along < 1.0
    assert (tmp_path / "ground_track.png").is_file() and (tmp_path / "estimates.png").is_file()
    assert (tmp_path / "report.json").is_file()


# -- the overpass deck (avoid_3d) -----------------------------------------------------------


@settings(max_examples=50, deadline=None)
@given(st.floats(80.0, 300.0), st.floats(15.0, 40.0), st.floats(20.0, 45.0),
       st.floats(-1.0, 1.0))
def test_parallax_ranger_recovers_the_edge_exactly(x_m: float, bottom_m: float,
                                                   altitude_m: float, climb_mps: float) -> None:
    from gcs.behaviours.obstacle_tracks import ParallaxRanger

    # An edge at the aircraft's own height stays on the horizon: no parallax to range it.
    assume(abs(bottom_m - altitude_m) > 3.0)
    ranger = ParallaxRanger(window_s=10.0, min_baseline_m=10.0)
    for k in range(20):
        t = 0.066 * k
        s, h = 22.0 * t, altitude_m + climb_mps * t
        ranger.add(t, s, h, math.atan2(bottom_m - h, x_m - s),
                   math.atan2(bottom_m + 30.0 - h, x_m - s))
    sol = ranger.solve()
    assert sol is not None
    assert sol.along_m == pytest.approx(x_m, rel=1e-6)
    assert sol.bottom_m == pytest.approx(bottom_m, abs=1e-6)
    assert sol.top_m == pytest.approx(bottom_m + 30.0, abs=1e-6)


def test_parallax_ranger_refuses_a_short_baseline_and_an_edge_on_the_horizon() -> None:
    from gcs.behaviours.obstacle_tracks import ParallaxRanger

    level = ParallaxRanger(min_baseline_m=15.0)
    for k in range(10):
        level.add(0.1 * k, 2.2 * k, 30.0, 0.0, None)
    assert level.solve() is None
    ranger = ParallaxRanger(min_baseline_m=15.0)
    for k in range(10):
        ranger.add(0.01 * k, 0.1 * k, 30.0, -0.05, None)
    assert ranger.solve() is None
    with pytest.raises(ValueError, match="finite"):
        ranger.add(1.0, math.nan, 30.0, 0.0, None)


def _deck_decision(bottom_m: float, top_m: float, altitude_m: float = 40.0,
                   deck_along_m: float = 400.0, own_along_m: float = 250.0,
                   floor_m: float = 5.0) -> tuple[str, float]:
    """avoid_3d's first command for a deck ranged from exact parallax observations."""
    from gcs.behaviours.scan_line_avoidance import Avoid3DBehaviour
    from gcs.behaviours.vision_avoidance import OwnState

    b = create_behaviour(GcsConfig(behaviour="avoid_3d", gains={
        **GAINS, "engage_range_m": 160.0, "safe_distance_m": 170.0, "max_dive_deg": 14.0,
        "max_climb_deg": 14.0}))
    assert isinstance(b, Avoid3DBehaviour)
    b.safety_floor(floor_m, 2.0)
    b._axis = (1.0, 0.0)
    for k in range(20):
        s = own_along_m - 22.0 * 0.066 * (19 - k)
        bottom_rad = math.atan2(bottom_m - altitude_m, deck_along_m - s)
        b.ranger.add(0.066 * k, s, altitude_m, bottom_rad,
                     math.atan2(top_m - altitude_m, deck_along_m - s))
    own = OwnState(19 * 0.066, own_along_m, 0.0, altitude_m, 0.0, math.radians(8.0), 0.0, 22.0, 0.0)
    setpoint, reason = b._decide(own, [])
    assert setpoint is not None
    return reason, setpoint.pitch_rad - math.radians(8.0)


def test_avoid_3d_dives_under_a_tall_deck_and_climbs_over_a_low_one() -> None:
    # Fig 3.19: climbing over 64 m costs more than diving under 24 m (a daemon floor of 5 m
    # leaves the descent room within the deck's 150 m), and the dive is flown at once.
    reason, pitch_change = _deck_decision(bottom_m=24.0, top_m=64.0)
    assert reason.startswith("committed under the overhead obstacle") and pitch_change < 0.0
    # The daemon's default floor (15 m, 2 s ahead) leaves no descent to 18 m within 150 m
    # that it would not trip on: the line under the deck is refused and the climb flown.
    reason, pitch_change = _deck_decision(bottom_m=24.0, top_m=64.0, floor_m=15.0)
    assert reason == "flying the cheapest gap" and pitch_change > 0.0
    # A low deck (bottom 12 m): no room below with the margin, over the top is cheaper.
    reason, pitch_change = _deck_decision(bottom_m=12.0, top_m=44.0)
    assert reason == "flying the cheapest gap" and pitch_change > 0.0


def _ranged_deck_behaviour(bottom_m: float = 24.0, top_m: float = 64.0,
                           deck_along_m: float = 400.0) -> object:
    """avoid_3d with a deck ranged from exact parallax observations at 40 m, ending at
    along-course 250 m and time 1.254 s."""
    from gcs.behaviours.scan_line_avoidance import Avoid3DBehaviour

    b = create_behaviour(GcsConfig(behaviour="avoid_3d", gains={
        **GAINS, "engage_range_m": 160.0, "safe_distance_m": 170.0, "max_dive_deg": 14.0,
        "max_climb_deg": 14.0}))
    assert isinstance(b, Avoid3DBehaviour)
    b._axis = (1.0, 0.0)
    for k in range(20):
        s = 250.0 - 22.0 * 0.066 * (19 - k)
        bottom_rad = math.atan2(bottom_m - 40.0, deck_along_m - s)
        b.ranger.add(0.066 * k, s, 40.0, bottom_rad, math.atan2(top_m - 40.0, deck_along_m - s))
    return b


def test_avoid_3d_under_the_deck_pushes_a_pull_out_climb_back_down() -> None:
    # Close in below the deck's bottom and climbing 5 deg after pulling out of the dive
    # (alpha 8 deg): the commanded flight path must point down toward the level below the
    # deck, not hold the climb into its bottom.
    from gcs.behaviours.scan_line_avoidance import Avoid3DBehaviour
    from gcs.behaviours.vision_avoidance import OwnState

    b = _ranged_deck_behaviour()
    assert isinstance(b, Avoid3DBehaviour)
    pitch, gamma = math.radians(13.0), math.radians(5.0)
    own = OwnState(1.3, 350.0, 0.0, 20.0, 0.0, pitch, 0.0, 22.0, gamma)
    setpoint, reason = b._decide(own, [])
    assert setpoint is not None and reason.startswith("committed under the overhead obstacle")
    assert setpoint.pitch_rad - (pitch - gamma) < 0.0


def test_avoid_3d_keeps_the_deck_while_committed_and_releases_past_it() -> None:
    # The deck's edge unseen for longer than 2 hold_s while under it: the last solution is
    # kept (forgetting it handed the aircraft to a mission climbing into it); a hold_s
    # flight past its near face releases the commitment.
    from gcs.behaviours.scan_line_avoidance import Avoid3DBehaviour
    from gcs.behaviours.vision_avoidance import OwnState

    b = _ranged_deck_behaviour()
    assert isinstance(b, Avoid3DBehaviour)
    level = math.radians(8.0)
    _, reason = b._decide(OwnState(1.3, 350.0, 0.0, 20.0, 0.0, level, 0.0, 22.0, 0.0), [])
    assert reason.startswith("committed under the overhead obstacle")
    _, reason = b._decide(OwnState(5.5, 390.0, 0.0, 19.0, 0.0, level, 0.0, 22.0, 0.0), [])
    assert reason.startswith("committed under the overhead obstacle")
    _, reason = b._decide(OwnState(7.5, 440.0, 0.0, 19.0, 0.0, level, 0.0, 22.0, 0.0), [])
    assert not reason.startswith("committed under the overhead obstacle")


def test_a_near_post_lined_up_with_a_far_one_gets_its_own_track() -> None:
    # Sweep run 014: after the corner, the post 70 m ahead came into view at the bearing of
    # the far post 500 m beyond it; its patches (7 deg wide where the far post's are 1 deg)
    # joined the far post's track, so no track ever held the near post, and the aircraft
    # flew into it believing it 500 m away.
    spec = CameraSpec(320, 240, math.radians(60.0), 0.0, 0.0)
    tracker = ObstacleTracker(TrackerConfig(object_radius_m=5.0), spec)
    fly_past_posts(tracker, [(520.0, 0.09, 0.0), (120.0, 0.0, 2.0)], 200)  # near from 2 s
    tracks = {t.track_id: t.range_m for t in tracker.tracks()}
    assert tracks.keys() == {0, 1}
    assert tracks[0] > 300.0  # the far post's track, started first, still on the far post
    assert abs(tracks[1] - (120.0 - 22.0 * 4.0)) < 8.0


def test_two_tracked_posts_seen_as_one_patch_without_a_foot_start_no_phantom() -> None:
    # Sweep run 012 (two_obstacles): banked, two tracked posts merged into one patch cut at
    # the bottom, so no foot; its width, both posts' and the gap, read as one post at 48 m
    # and started a track there that drifted beside the aircraft.
    spec = CameraSpec(320, 240, math.radians(60.0), 0.0, 0.0)
    tracker = ObstacleTracker(TrackerConfig(object_radius_m=5.0, foot_range=True), spec)
    fly_past_posts(tracker, [(200.0, -0.05, 0.0), (230.0, 0.05, 0.0)], 50)
    assert len(tracker.tracks()) == 2
    fly_frames(tracker, lambda capture: [
        merged_patch(capture, [(200.0, -0.05), (230.0, 0.05)])], 100, first_step=50)
    assert sorted(t.track_id for t in tracker.tracks()) == [0, 1]
    # Each post's outer edge is its own: fused as an edge, it keeps both tracks.
    assert tracker.outcomes["merged_edge_fused"] >= 20


def test_a_tracked_post_merged_with_untracked_neighbours_keeps_its_track_on_its_own_edge(
        ) -> None:
    # Sweep run 010 (two_obstacles): three posts in one patch, cut at the bottom once near
    # (no foot). Its width, fused as the tracked post's, was gated frame after frame until
    # the track was lost, then read as one post at 45 m where the nearest stood at 103 m.
    # The patch's left edge is the tracked post's own: fused as an edge, the track holds.
    spec = CameraSpec(320, 240, math.radians(60.0), 0.0, 0.0)
    tracker = ObstacleTracker(TrackerConfig(object_radius_m=5.0, foot_range=True), spec)
    fly_past_posts(tracker, [(150.0, -0.02, 0.0)], 60)
    assert [t.track_id for t in tracker.tracks()] == [0]
    fly_frames(tracker, lambda capture: [
        merged_patch(capture, [(150.0, -0.02), (160.0, 0.06)])], 260, first_step=60)
    tracks = tracker.tracks()
    assert [t.track_id for t in tracks] == [0]  # no phantom from the merged width
    # The made-up sightings hold each post at its bearing while its range closes.
    assert abs(tracks[0].range_m - (150.0 - 22.0 * tracks[0].time_s)) < 3.0
    assert abs(tracks[0].bearing_rad - -0.02) < 0.01
    assert tracker.outcomes["merged_edge_fused"] > 40


@pytest.mark.parametrize(("merged_radius_m", "outcome"), [
    (5.6, "restarted_on_foot"), (6.5, "track_replaced_by_foot")])
def test_a_track_started_on_a_merged_width_gives_way_to_the_foot(
        merged_radius_m: float, outcome: str) -> None:
    # Sweep run 036 (two_obstacles): a post 99 m away, merged with one behind it and cut at
    # the bottom, started its track from the merged width at 77 m; its feet (87-91 m), seen
    # a moment later, were gated as outliers while the post closed. A foot near the track's
    # range is associated, and two gated in a row restart the track from the foot; one too
    # far to associate starts a track that replaces the old one inside its patch. Either
    # way under a new id (the old estimate may have been another post's); left alone, the
    # old track would hold its wrong range until lost (2 s).
    spec = CameraSpec(320, 240, math.radians(60.0), 0.0, 0.0)
    tracker = ObstacleTracker(TrackerConfig(object_radius_m=5.0, foot_range=True), spec)

    def patches(capture: float) -> list[FrameObstacle]:
        range_m = 120.0 - 22.0 * capture
        if capture + 0.33 < 1.0:  # merged: as wide as a larger post, cut at the bottom
            return [post_patch(capture, range_m, 0.05, radius_m=merged_radius_m)]
        return [dataclasses.replace(post_patch(capture, range_m, 0.05), bottom_clipped=False,
                                    bottom_elevation_rad=-math.atan2(40.0, range_m - 5.0))]

    fly_frames(tracker, patches, 80)
    tracks = tracker.tracks()  # 0.6 s after the first foot
    assert [t.track_id for t in tracks] == [1]
    assert tracker.outcomes[outcome] == 1
    assert abs(tracks[0].range_m - (120.0 - 22.0 * tracks[0].time_s)) < 2.0


@pytest.mark.parametrize("foot_range", [False, True])
def test_a_patch_whose_bottom_is_above_the_horizon_starts_no_post_track(
        foot_range: bool) -> None:
    # Sweep run 038 (two_obstacles): banked, the top of a post 95 m away showed across a
    # corner of the image as a sliver 0.8 deg wide, its bottom in view and above the
    # horizon; its width started a track at 772 m. A post standing on the ground, whole
    # with its bottom in view, shows that bottom below the horizon.
    spec = CameraSpec(320, 240, math.radians(60.0), 0.0, 0.0)
    tracker = ObstacleTracker(TrackerConfig(object_radius_m=5.0, foot_range=foot_range), spec)
    fly_frames(tracker, lambda capture: [dataclasses.replace(
        post_patch(capture, 700.0, 0.7), bottom_clipped=False, bottom_elevation_rad=0.35)], 40)
    assert len(tracker.tracks()) == (0 if foot_range else 1)


def _held_edge_pass(post_n: float, post_e: float, hold_rad: float, steps: int,
                    speed_mps: float = 22.0) -> list[tuple[float, float, float, float, float]]:
    """(time, heading, roll, range, bearing) every 0.02 s of a flight north toward a post on
    the left that, once the post's right edge reaches `hold_rad`, turns left to hold that edge
    there (the seed law's pass, its left edge beyond the left border of a 60 deg view)."""
    n = e = psi = 0.0
    holding = False
    out = []
    for k in range(steps):
        dn, de = post_n - n, post_e - e
        rng, los = math.hypot(dn, de), math.atan2(de, dn)
        edge = math.asin(5.0 / rng)
        rate = 0.0
        if holding or wrap_pi(los - psi) + edge < hold_rad:
            holding = True
            new_psi = los + edge - hold_rad
            rate = wrap_pi(new_psi - psi) / 0.02 if k else 0.0
            psi = new_psi
        out.append((0.02 * k, psi, math.atan(speed_mps * rate / 9.80665), rng,
                    wrap_pi(los - psi)))
        n += speed_mps * math.cos(psi) * 0.02
        e += speed_mps * math.sin(psi) * 0.02
    return out


@pytest.mark.parametrize("edge_after_s", [None, 1.0])
def test_a_post_cut_by_the_border_while_passed_stays_tracked_on_its_visible_edge(
        edge_after_s: float | None) -> None:
    # Sweep run 022: passing a post close abeam, its patch was cut by the image border for
    # more than the filter's 2 s, gave no size, and the track was dropped with the post
    # still in the image; the supervisor handed back beside it. The visible edge is exact.
    # Off by default (TrackerConfig): the track is then lost, as in run 022.
    spec = CameraSpec(320, 240, math.radians(60.0), 0.0, 0.0)
    tracker = ObstacleTracker(TrackerConfig(object_radius_m=5.0, edge_after_s=edge_after_s),
                              spec)
    truth = _held_edge_pass(100.0, -35.0, math.radians(-26.0), 232)
    half_view = 0.5 * spec.hfov_rad
    clipped_for = 0.0
    for k, (t, psi, roll, _, _) in enumerate(truth):
        tracker.add_inertial(InertialSample(t, 22.0, roll, heading_rad=psi))
        if k % 4 == 0 and t >= 0.4:
            cap_t, _, _, rng, bearing = truth[k - round(0.32 / 0.02)]
            half = math.asin(5.0 / rng)
            left, cut = bearing - half, bearing - half < -half_view
            clipped_for += 0.08 if cut else 0.0
            tracker.add_frame([FrameObstacle(cap_t, max(left, -half_view), bearing + half,
                                             -0.3, 0.5, cut, False, True, True, 40.0, 400)])
    assert clipped_for > 2.5  # longer than the filter's lost_after_s
    tracks = tracker.tracks()
    if edge_after_s is None:
        assert tracks == [] and "edge_fused" not in tracker.outcomes
        return
    assert len(tracks) == 1
    _, _, _, rng, bearing = truth[-1]
    assert abs(tracks[0].range_m - rng) < 3.0
    assert abs(tracks[0].bearing_rad - bearing) < math.radians(2.0)
    assert tracker.outcomes.get("edge_fused", 0) > 20


def test_a_passed_post_out_of_view_is_dropped_instead_of_coasting() -> None:
    # A post passed close abeam leaves the view; its track, no longer corrected, drifted for
    # the filter's 2 s (bearing errors of 4-8 deg in the pinned sweep run 0) while the
    # nearest-track estimate still reported it.
    spec = CameraSpec(320, 240, math.radians(60.0), 0.0, 0.0)
    tracker = ObstacleTracker(TrackerConfig(object_radius_m=5.0, edge_after_s=1.0,
                                            out_of_view_drop_s=1.0), spec)
    post_n, post_e, half_view = 70.0, -18.0, 0.5 * spec.hfov_rad
    last_seen = None
    tracked_at = []
    for k in range(200):
        t = 0.02 * k
        tracker.add_inertial(InertialSample(t, 22.0, 0.0))
        if k % 4 == 0 and t >= 0.4:
            cap_t = t - 0.32
            dn, de = post_n - 22.0 * cap_t, post_e
            rng, bearing = math.hypot(dn, de), math.atan2(de, dn)
            half = math.asin(5.0 / rng)
            if bearing + half > -half_view:  # some of it in view
                last_seen = cap_t
                cut = bearing - half < -half_view
                tracker.add_frame([FrameObstacle(cap_t, max(bearing - half, -half_view),
                                                 bearing + half, -0.3, 0.5, cut, False, True,
                                                 True, 40.0, 400)])
        tracked_at.append((t, bool(tracker.tracks())))
    assert last_seen is not None and 4.0 - last_seen > 1.6
    gone = [t for t, tracked in tracked_at if t > last_seen and not tracked]
    assert gone and gone[0] - last_seen < 1.2  # out_of_view_drop_s, not the filter's 2 s
    assert tracker.outcomes.get("track_left_view") == 1


@pytest.mark.parametrize(("roll_deg", "pitch_deg", "yaw_deg"), [(29.0, 11.0, 6.0),
                                                                (36.0, 0.0, 0.0)])
def test_avoid_3d_starts_no_post_track_on_a_deck_cut_by_the_border_of_a_banked_image(
        roll_deg: float, pitch_deg: float, yaw_deg: float) -> None:
    # Underpass sweep run 000 (and seven more): in the first turn the deck's band, tilted by
    # the bank, is cut by the image's bottom (or top) border near a corner, never by a side;
    # "cut at the top or bottom" made it upright, and its 55 deg of width, read as a 5 m
    # post's, started a track 8 m ahead that the report paired with a pillar.
    from gcs.behaviours.scan_line_avoidance import Avoid3DBehaviour
    from sitl.world import Box
    from vision.messages import InertialSample

    spec = CameraSpec(640, 480, math.radians(60.0), 0.0, 0.0)
    deck = Box(431.3, 0.0, 14.5, 400.0, math.radians(12.4), 44.6, 28.85, "red")
    post = Cylinder(300.0, 30.0, 5.0, 80.0)
    roll, pitch, yaw = (math.radians(v) for v in (roll_deg, pitch_deg, yaw_deg))
    seen = []
    for world in (World(obstacles=(deck,)), World(obstacles=(post,))):
        frame = CameraRenderer(world, spec).render(np.array([40.0, -20.0, -39.5]), roll,
                                                   pitch, yaw, with_mask=False)
        seen.append(frame_obstacles(spec, frame.image_bgr, 1.0, roll, pitch, 39.5))
    cut = seen[0]
    assert len(cut) == 1 and cut[0].wider_than_tall
    assert (cut[0].top_clipped or cut[0].bottom_clipped) and cut[0].upright
    assert not (cut[0].left_clipped or cut[0].right_clipped)
    b = create_behaviour(GcsConfig(behaviour="avoid_3d", gains={
        "width_px": 640.0, "height_px": 480.0, "hfov_deg": 60.0, "obstacle_radius_m": 5.0}))
    assert isinstance(b, Avoid3DBehaviour)
    posts_tracker = ObstacleTracker(TrackerConfig(object_radius_m=5.0), spec)
    for tracker in (b.tracker, posts_tracker):
        tracker.add_inertial(InertialSample(1.0, 22.0, roll, heading_rad=yaw, pitch_rad=pitch))
        tracker.add_frame(cut)
    # The posts' tracker (single_obstacles keeps its classification) takes the deck for a
    # post at a range its angular size makes absurd; avoid_3d's starts nothing on it.
    assert [t.range_m < 20.0 for t in posts_tracker.tracks()] == [True]
    assert b.tracker.tracks() == []
    # A post (taller than wide, cut at the top) is still a post to avoid_3d.
    b.tracker.add_frame(seen[1])
    assert [abs(t.range_m - math.hypot(260.0, 50.0)) < 60.0 for t in b.tracker.tracks()] \
        == [True]


def test_avoid_3d_keeps_a_begun_dive_under_the_deck_that_algorithm_2_would_refuse_now() -> None:
    # Underpass sweep run 016: 170 m short of the deck, half-way down at 28 m and 28 m/s,
    # the floor law's approach to the 15 m floor needs 218 m to the height under the deck, so
    # Algorithm 2, run afresh, refuses the line under it and, with no climb over the 72 m top
    # either, turns away at full bank (the mission then flew back into the deck's face).
    # Once begun, the dive is kept.
    from gcs.behaviours.scan_line_avoidance import Avoid3DBehaviour
    from gcs.behaviours.vision_avoidance import OwnState

    half_way = OwnState(1.5, 230.0, 0.0, 28.0, 0.0, 0.0, 0.0, 28.0, math.radians(-6.0))
    fresh = _ranged_deck_behaviour(bottom_m=24.0, top_m=72.0)
    diving = _ranged_deck_behaviour(bottom_m=24.0, top_m=72.0)
    assert isinstance(fresh, Avoid3DBehaviour) and isinstance(diving, Avoid3DBehaviour)
    for b in (fresh, diving):
        b.safety_floor(15.0, 2.0)
    _, reason = fresh._decide(half_way, [])
    assert reason == "no feasible gap: maximum roll and climb"
    assert fresh._descent_needed_m(half_way) > 400.0 - 230.0
    _, reason = diving._decide(OwnState(1.3, 180.0, 0.0, 40.0, 0.0, math.radians(8.0), 0.0,
                                        22.0, 0.0), [])
    assert reason.startswith("committed under the overhead obstacle")
    setpoint, reason = diving._decide(half_way, [])
    assert reason.startswith("committed under the overhead obstacle")
    assert setpoint is not None and setpoint.roll_rad == 0.0 and setpoint.pitch_rad < 0.0


def test_avoid_3d_begins_the_dive_under_a_deck_for_the_tailwind_and_the_speed_it_gains() -> None:
    # Underpass sweep runs 097 (7.5 m/s of tailwind at 20.4 m/s) and 050 (25.9 m/s, 30.5 m/s
    # in the dive): the descent covers the ground at the dive's speed plus the wind, and the
    # dives begun for the still-air airspeed reached the deck 2-4 m above the level planned.
    # The engage range is the ground distance at the energy-held dive speed plus the wind
    # along the deck's axis; whether a dive can still make it keeps the still-air figure.
    from gcs.behaviours.scan_line_avoidance import DIVE_REACT_S, Avoid3DBehaviour
    from gcs.behaviours.vision_avoidance import OwnState
    from guidance.decision_3d import descent_distance_m, dive_airspeed_mps

    b = _ranged_deck_behaviour(bottom_m=30.0, top_m=70.0)
    assert isinstance(b, Avoid3DBehaviour)
    b.safety_floor(15.0, 2.0)
    airspeed, level = 22.0, 30.0 - 6.0
    still = OwnState(1.3, 250.0, 0.0, 40.0, 0.0, 0.1, 0.0, airspeed, 0.0, (airspeed, 0.0))
    tail = dataclasses.replace(still, ground_velocity_ne_mps=(airspeed + 7.5, 0.0))
    assert b._deck_range_m(still) is not None and b.deck is not None
    assert b.deck.bottom_m == pytest.approx(30.0, abs=1e-6)
    dive = dive_airspeed_mps(airspeed, 40.0, level)
    assert dive == pytest.approx(math.sqrt(airspeed**2 + 2.0 * 9.80665 * 16.0))
    # (At a ground speed of 1 m/s the distance is the time.)
    t_s = descent_distance_m(40.0, level, 16.0, 4.0, airspeed, math.radians(14.0), 1.0)
    assert b._deck_engage_m(still) == pytest.approx((t_s + DIVE_REACT_S) * dive, rel=1e-3)
    assert b._deck_engage_m(tail) == pytest.approx((t_s + DIVE_REACT_S) * (dive + 7.5),
                                                   rel=1e-3)
    # A crosswind, or the heading off the axis, adds nothing along it.
    cross = dataclasses.replace(still, yaw_rad=0.3, ground_velocity_ne_mps=(
        airspeed * math.cos(0.3), airspeed * math.sin(0.3) + 5.0))
    assert b._deck_engage_m(cross) == pytest.approx(b._deck_engage_m(still), rel=1e-3)
    # Can a dive still make it: the still-air figure to 0.5 m over the level, as before.
    assert b._descent_needed_m(tail) == pytest.approx(
        descent_distance_m(40.0, level + 0.5, 16.0, 4.0, airspeed, math.radians(14.0))
        + 1.5 * airspeed, rel=1e-6)


def test_avoid_3d_dives_below_the_margin_level_under_the_deck_within_the_floor() -> None:
    # The dive aimed at vertical_margin_m (6 m) under the deck's bottom, which is 4.5 m of
    # clearance for the 1.5 m half span against a 4 m criterion: every shortfall failed
    # (underpass sweep 60/100). It now aims 1 m lower, and never under 0.5 m over the floor
    # law's asymptote (floor + 1 m).
    from gcs.behaviours.scan_line_avoidance import Avoid3DBehaviour
    from gcs.behaviours.vision_avoidance import OwnState

    for bottom, target in ((30.0, 23.0), (24.0, 17.0), (23.0, 16.5), (22.0, 16.0)):
        b = _ranged_deck_behaviour(bottom_m=bottom, top_m=70.0)
        assert isinstance(b, Avoid3DBehaviour)
        b.safety_floor(15.0, 2.0)
        own = OwnState(1.3, 380.0, 0.0, bottom - 6.0, 0.0, 0.1, 0.0, 22.0, 0.0)
        assert b._deck_range_m(own) is not None
        assert b._dive_target_m() == pytest.approx(target, abs=1e-6)
        _, reason = b._decide(own, [])
        assert reason.startswith("committed under the overhead obstacle")
        assert b._gamma_cmd is not None
        # At the margin level the dive still descends where the floor leaves room.
        assert (b._gamma_cmd < -0.01) == (target < bottom - 6.0)


def test_avoid_3d_integrates_the_flight_path_flown_above_the_command_in_the_dive() -> None:
    # Underpass sweep runs 050 and 016: 4-5 m/s faster after the dive, the aircraft flew
    # 2-4 deg above the floor law's command for 3 s under the proportional feedback alone
    # and reached the deck's face 2-3 m high. The error, while small (the loop tracking, not
    # the dive's first pitch-over), is integrated into the pitch setpoint, bounded.
    from gcs.behaviours.scan_line_avoidance import FP_I_LIMIT_RAD, Avoid3DBehaviour
    from gcs.behaviours.vision_avoidance import OwnState

    b = _ranged_deck_behaviour(bottom_m=30.0, top_m=70.0)
    assert isinstance(b, Avoid3DBehaviour)
    b.safety_floor(15.0, 2.0)
    pitches = []
    for k in range(150):
        own = OwnState(1.3 + 0.04 * k, 330.0, 0.0, 26.0, 0.0, math.radians(3.0), 0.0, 29.0,
                       math.radians(-1.0))
        setpoint, reason = b._decide(own, [])
        assert setpoint is not None and reason.startswith("committed under the overhead")
        pitches.append(setpoint.pitch_rad)
    assert b._gamma_cmd is not None and b._gamma_cmd < math.radians(-3.0)
    # The same state every tick: the setpoint walks down, then stops at the bound.
    assert pitches[40] < pitches[1] - math.radians(0.5)
    assert pitches[-1] == pytest.approx(pitches[-2])
    assert pitches[1] - pitches[-1] == pytest.approx(FP_I_LIMIT_RAD, abs=math.radians(0.3))


def test_avoid_3d_drops_the_dive_s_integral_once_the_flight_path_is_below_the_command() -> None:
    # Underpass sweep runs 090 and 061: a gust held the flight path above the command long
    # enough to wind the pitch-down integral to its bound; after it the stored pitch-down,
    # unwound at its own slow rate, flew the aircraft 2 deg below the command, the floor
    # tripped 20 m up, and the mission climbed into the deck's bottom (0.63 and 0.76 m).
    # The integral only removes a flight path held above the command: below it, it is gone.
    from gcs.behaviours.scan_line_avoidance import Avoid3DBehaviour
    from gcs.behaviours.vision_avoidance import OwnState

    b = _ranged_deck_behaviour(bottom_m=30.0, top_m=70.0)
    assert isinstance(b, Avoid3DBehaviour)
    b.safety_floor(15.0, 2.0)

    def above(k: int) -> OwnState:
        return OwnState(1.3 + 0.04 * k, 330.0, 0.0, 26.0, 0.0, math.radians(3.0), 0.0, 29.0,
                        math.radians(-1.0))

    pitches = []
    for k in range(150):
        setpoint, _ = b._decide(above(k), [])
        assert setpoint is not None
        pitches.append(setpoint.pitch_rad)
    assert b._fp_integral < 0.0 and b._gamma_cmd is not None
    below = OwnState(1.3 + 0.04 * 150, 330.0, 0.0, 26.0, 0.0, math.radians(3.0), 0.0, 29.0,
                     b._gamma_cmd - math.radians(0.5))
    _, reason = b._decide(below, [])
    assert reason.startswith("committed under the overhead")
    assert b._fp_integral == 0.0
    # Above the command again, the integral starts from nothing, not from its bound.
    setpoint, _ = b._decide(above(151), [])
    assert setpoint is not None
    assert setpoint.pitch_rad == pytest.approx(pitches[1], abs=math.radians(0.3))
    assert setpoint.pitch_rad - pitches[-1] > math.radians(2.5)


def test_avoid_3d_levels_the_dive_when_the_floor_would_trip_on_the_sink_flown() -> None:
    # Underpass: a gust in the floor law's tail flew 5.3 deg of sink at 27.7 m/s, 19.8 m up
    # (the command was 2 deg): the floor's prediction 19.8 - 2 x 2.6 m fell under 15 m, the
    # floor handed back, and the mission climbed into the deck's bottom. The floor's own
    # prediction from the sink flown now levels the command before that.
    from gcs.behaviours.scan_line_avoidance import Avoid3DBehaviour
    from gcs.behaviours.vision_avoidance import OwnState

    b = _ranged_deck_behaviour(bottom_m=26.0, top_m=70.0)
    assert isinstance(b, Avoid3DBehaviour)
    b.safety_floor(15.0, 2.0)
    calm = OwnState(1.3, 350.0, 0.0, 20.5, 0.0, math.radians(2.0), 0.0, 27.7,
                    math.radians(-2.0))
    _, reason = b._decide(calm, [])
    assert reason.startswith("committed under the overhead obstacle")
    assert b._gamma_cmd is not None and b._gamma_cmd < 0.0
    sinking = dataclasses.replace(calm, time_s=1.34, flight_path_rad=math.radians(-5.3))
    setpoint, _ = b._decide(sinking, [])
    assert b._gamma_cmd is not None and b._gamma_cmd >= 0.0
    assert setpoint is not None and setpoint.pitch_rad > math.radians(2.0)
