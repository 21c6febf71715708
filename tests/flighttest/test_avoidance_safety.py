"""Avoidance that is safe under variation (issue 16): the success criterion, and the root
causes of the flights that failed it, each driven through the behaviour or a whole flight.

* a far post segmented into stacked fragments is one obstacle (one track, one range);
* a post on the mission leg the aircraft will fly takes command even while the current
  course misses it; a post seen only cut by the image border does too;
* the two flights of the issue (sweep run single_obstacles-021; every post moved 6 m east
  and 12 m south) keep at least half the safety margin.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from flighttest.flight_harness import (
    SafetyCriteria,
    estimate_consistency,
    failure_causes,
    fly_in_process,
)
from flighttest.scenario import FlightScenario as Scenario
from flighttest.scenario import load_flight_scenario as load_scenario
from gcs.behaviours import create_behaviour
from gcs.behaviours.edge_avoidance import SingleObstacleBehaviour
from gcs.behaviours.interface import BehaviourInputs
from gcs.behaviours.obstacle_tracks import FrameObstacle, TrackedObstacle, frame_obstacles
from gcs.behaviours.vision_avoidance import OwnState, VisionAvoidance
from gcs.config_schema import GcsConfig
from gcs.link import MissionItemInt
from guidance.messages import PassSide
from guidance.single_obstacle import AvoidanceMode, SupervisorState
from sitl.render import CameraRenderer, RenderOptions
from sitl.scenario import WindConfig
from sitl.world import Cylinder, World
from tests.gcs.test_avoidance import GAINS, ORIGIN, SPEC, _Kinematic
from vision.camera import CameraSpec
from vision.frames import wrap_pi
from vision.geodesy import geodetic_from_ned

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


# -- the vision front end ------------------------------------------------------------------


def test_a_post_broken_into_stacked_fragments_is_one_obstacle() -> None:
    image = np.full((SPEC.height_px, SPEC.width_px, 3), 200, np.uint8)
    # A red column 3 px wide, cut twice across by noise: three patches at one bearing.
    for top, bottom in ((30, 50), (53, 70), (74, 95)):
        image[top:bottom, 100:103] = (0, 0, 220)
    obstacles = frame_obstacles(SPEC, image, 1.0, 0.0, 0.0, 40.0, min_area_px=5)
    assert len(obstacles) == 1
    ob = obstacles[0]
    assert ob.area_px == 3 * (20 + 17 + 21)
    assert ob.top_elevation_rad - ob.bottom_elevation_rad > math.radians(20.0)


def test_a_banked_far_post_broken_into_small_fragments_keeps_its_foot() -> None:
    # Single_obstacles seed-1 run 047 at 26.0 s: a post 519 m out, 3 px wide and tilted by
    # a 32.6 deg bank, segmented as five pieces down its length; the three lowest (12-19
    # px) were each under min_area_px and dropped, the patch ended at 0.07 deg below the
    # horizontal and its foot read 34 km. Here: those pieces, on the flight's 320 x 240
    # camera, at its attitude and altitude.
    spec = CameraSpec(320, 240, math.radians(60.0))
    image = np.full((240, 320, 3), (230, 200, 170), np.uint8)
    for u, v, w, h in ((237, 28, 5, 7), (242, 36, 11, 16), (254, 55, 3, 4), (256, 60, 3, 4),
                       (260, 67, 4, 4)):
        image[v:v + h, u:u + w] = (20, 15, 70)
    roll, pitch, altitude = math.radians(32.56), math.radians(-1.72), 41.16
    obstacles = frame_obstacles(spec, image, 26.0, roll, pitch, altitude, min_area_px=20)
    assert len(obstacles) == 1
    depression = -obstacles[0].bottom_elevation_rad
    assert math.degrees(depression) == pytest.approx(4.4, abs=0.3)
    assert altitude / math.tan(depression) == pytest.approx(519.0, rel=0.1)
    # A lone piece that small is still no obstacle.
    alone = np.full((240, 320, 3), (230, 200, 170), np.uint8)
    alone[60:64, 256:259] = (20, 15, 70)
    assert frame_obstacles(spec, alone, 26.0, roll, pitch, altitude, min_area_px=20) == []


# -- taking command along where the aircraft will fly --------------------------------------


def _mission(points_ne: list[tuple[float, float]]) -> list[MissionItemInt]:
    items = [MissionItemInt(16, x=0, y=0, z=0.0)]
    for n, e in points_ne:
        lat, lon, _ = geodetic_from_ned(ORIGIN, n, e, -40.0)
        items.append(MissionItemInt(16, x=round(math.degrees(lat) * 1e7),
                                    y=round(math.degrees(lon) * 1e7), z=40.0))
    return items


def _watch(behaviour: VisionAvoidance, world: World, ac: _Kinematic, duration_s: float
           ) -> list[float]:
    """Fly `ac` straight (the mission's course) while the behaviour watches: the times it
    wants command."""
    renderer = CameraRenderer(world, SPEC, RenderOptions(noise_std=2.0, seed=1))
    queue: list[tuple[float, object]] = []
    wanted = []
    dt, frame_dt, next_frame, index = 0.02, 1.0 / 15.0, 0.0, 0
    for k in range(round(duration_s / dt)):
        t = k * dt
        if t + 1e-9 >= next_frame:
            next_frame += frame_dt
            image = renderer.render(np.array([ac.north_m, ac.east_m, -ac.altitude_m]),
                                    ac.roll_rad, 0.0, ac.yaw_rad, with_mask=False).image_bgr
            queue.append((t + 0.33, ac.frame(image, t, index)))
            index += 1
        while queue and queue[0][0] <= t + 1e-9:
            behaviour.observe_raw_frame(queue.pop(0)[1])
        if behaviour.wants_command(ac.inputs(t)):
            wanted.append(t)
        ac.step(None, dt)
    return wanted


def _single() -> VisionAvoidance:
    behaviour = create_behaviour(GcsConfig(behaviour="single_obstacle", gains=dict(GAINS)))
    assert isinstance(behaviour, VisionAvoidance)
    return behaviour


@pytest.mark.parametrize("with_mission", [False, True])
def test_a_post_on_the_leg_being_joined_takes_command_though_the_course_misses_it(
        with_mission: bool) -> None:
    # The aircraft flies north 25 m east of the leg it is joining; the post stands on the
    # leg 80 m ahead, 25 m off the present course (clearance_m 10 + R 5 = 15 m).
    world = World(obstacles=(Cylinder(80.0, 0.0, 5.0, 90.0),))
    behaviour = _single()
    if with_mission:
        behaviour.mission_downloaded(_mission([(0.0, 0.0), (500.0, 0.0)]))
    wanted = _watch(behaviour, world, _Kinematic(east_m=25.0), 3.0)
    assert bool(wanted) is with_mission


def test_a_post_seen_only_cut_by_the_image_border_takes_command() -> None:
    # 26.6 deg right at 67 m: its right edge lies beyond the 30 deg half view in every frame,
    # so no track starts on it; it stands on the leg 30 m east of the course.
    world = World(obstacles=(Cylinder(60.0, 30.0, 5.0, 90.0),))
    behaviour = _single()
    behaviour.mission_downloaded(_mission([(0.0, 30.0), (500.0, 30.0)]))
    wanted = _watch(behaviour, world, _Kinematic(), 1.5)
    assert behaviour.tracker.outcomes.get("track_started", 0) == 0
    assert wanted


# -- the success criterion -------------------------------------------------------------------


def _report(**over: object) -> dict[str, object]:
    base: dict[str, object] = {"collided": False, "min_clearance_m": 6.0,
                               "min_altitude_m": 35.0, "waypoints_reached": 4,
                               "nonfinite_values_sent": 0, "range_rmse_m": 2.0,
                               "bearing_rmse_rad": 0.01, "nees_mean": 5.0}
    return {**base, **over}


@pytest.mark.parametrize("over, cause", [
    ({}, None),
    ({"min_clearance_m": 0.17}, "clearance 0.17 m < required 4.00 m"),
    ({"collided": True, "collided_at_s": 31.7}, "collision at 31.7 s"),
    ({"min_altitude_m": 3.0}, "below the floor"),
    ({"waypoints_reached": 1}, "1 of 4 waypoints reached"),
    ({"nonfinite_values_sent": 2}, "2 non-finite values sent"),
    ({"range_rmse_m": 177.0}, "estimate diverged: range RMSE 177.0 m"),
    ({"bearing_rmse_rad": 0.2}, "estimate diverged: bearing RMSE 0.200 rad"),
    ({"nees_mean": 5000.0}, "estimator inconsistent"),
])
def test_a_run_succeeds_only_when_safe(over: dict[str, object], cause: str | None) -> None:
    causes = failure_causes(_report(**over), SafetyCriteria(required_clearance_m=4.0,
                                                            waypoints_due=4))
    if cause is None:
        assert causes == []
    else:
        assert len(causes) == 1 and cause in causes[0]


def test_estimates_are_judged_against_the_post_their_track_belongs_to() -> None:
    # Straight north at 22 m/s between two posts; one track holds the west post, but a
    # second track jumps onto the east post's bearing with the west post's range.
    world = World(obstacles=(Cylinder(100.0, -20.0, 5.0, 90.0), Cylinder(100.0, 20.0, 5.0, 90.0)))
    t = np.arange(0.0, 3.0, 0.1)
    truth = {"time_s": t, "north_m": 22.0 * t, "east_m": 0.0 * t, "yaw_rad": 0.0 * t}
    rng = np.hypot(100.0 - 22.0 * t, 20.0)
    west = np.arctan2(-20.0, 100.0 - 22.0 * t)
    good = np.column_stack([t, rng, west, 0.0 * t, 1.0 + 0.0 * t, 0.01 + 0.0 * t])
    stats = estimate_consistency(good, truth, world)
    assert stats.range_rmse_m == pytest.approx(0.0, abs=1e-9)
    assert stats.nees_mean == pytest.approx(0.0, abs=1e-9)
    # The same numbers under one track id that half the time points at the east post:
    # the association is per track, so the wrong half shows as a large error.
    jumped = good.copy()
    jumped[15:, 2] = -west[15:]
    stats = estimate_consistency(jumped, truth, world)
    assert stats.bearing_rmse_rad is not None and stats.bearing_rmse_rad > 0.2
    assert stats.nees_mean is not None and stats.nees_mean > 100.0


# -- the two flights of the issue ------------------------------------------------------------


def sweep_run_021() -> Scenario:
    """Run 021 of the issue's `gcs sweep --runs 24` (the randomisation as it was then:
    start, heading, posts, wind and seed of that run, written out)."""
    base = load_scenario(EXAMPLES / "single_obstacles.toml")
    posts = [(252.330, 1.986), (502.473, 245.297), (246.284, 502.039), (-2.144, 243.899)]
    return dataclasses.replace(
        base, name="single_obstacles-021", seed=754659930,
        aircraft=dataclasses.replace(base.aircraft, north_m=-2.764, east_m=13.353,
                                     heading_deg=-5.742),
        obstacles=[dataclasses.replace(o, north_m=n, east_m=e)
                   for o, (n, e) in zip(base.obstacles, posts, strict=True)],
        wind=WindConfig(speed_mps=4.552, from_deg=227.711, gusts="light"))


def _flight_causes(scenario_name: str, duration_s: float, scenario: object) -> list[str]:
    result = fly_in_process(scenario, duration_s=duration_s, plots=False)  # type: ignore[arg-type]
    rep = result.report
    assert rep["avoidance_events"], scenario_name
    return failure_causes(rep, SafetyCriteria(required_clearance_m=4.0))


@pytest.mark.slow
def test_sweep_run_021_clears_the_post_after_the_first_corner() -> None:
    """Run 021 of `gcs sweep --runs 24`: the post 245 m after the corner at waypoint 1 was
    only ever seen cut by the image border as the turn swung the view onto it, and its far
    neighbour split into four tracks; the aircraft flew into it at 31.7 s."""
    assert _flight_causes("021", 36.0, sweep_run_021()) == []


@pytest.mark.slow
def test_posts_moved_6_m_east_and_12_m_south_are_all_taken_on() -> None:
    """The issue's second flight: the post on the south leg (6 m east of it) was passed
    without an avoidance event, 1.6 m from the wing-span sphere in this harness."""
    base = load_scenario(EXAMPLES / "single_obstacles.toml")
    moved = dataclasses.replace(base, obstacles=[
        dataclasses.replace(o, north_m=o.north_m - 12.0, east_m=o.east_m + 6.0)
        for o in base.obstacles])
    assert _flight_causes("moved", 62.0, moved) == []


# -- the demo's flight (`make demo`): one take-command a post, and the post kept clear ------


def _avoiding(behaviour: VisionAvoidance, side: PassSide, time_s: float,
              latched_course_rad: float) -> None:
    assert isinstance(behaviour, SingleObstacleBehaviour)
    behaviour.state = SupervisorState(AvoidanceMode.AVOIDING, side, 0.0, 0.0, 5.0,
                                      time_s - 0.4)
    behaviour._latched_course = latched_course_rad


def _own(time_s: float, north_m: float, east_m: float, yaw_deg: float) -> OwnState:
    yaw = math.radians(yaw_deg)
    return OwnState(time_s, north_m, east_m, 40.0, yaw, 0.1, yaw, 22.0, 0.0)


def test_a_post_cut_by_the_border_as_it_is_passed_stays_where_it_was() -> None:
    # The demo's second post (at 33.8 s): passing it on its left, its track's bearing has
    # moved past the gate while its patch, captured 0.35 s ago, is still cut by the right
    # border. Its visible width puts a stand-in at R / sin(width / 2) = 45 m, 22 m beyond
    # the post: remembered there, the law turned back toward the post (5.6 m to the sphere).
    behaviour = _single()
    _avoiding(behaviour, PassSide.LEFT, 10.0, math.radians(107.0))
    patch = FrameObstacle(9.65, 0.315, 0.537, -0.23, 0.55, False, True, True, True, 40.6, 16693)
    behaviour._last_frame_obstacles = [patch]
    track = TrackedObstacle(2, 10.0, 23.2, math.radians(42.7), 5.0, 1.0, 9.65, patch,
                            math.inf, -math.inf, 0.01)
    behaviour._decide(_own(10.0, 10.0, -22.0, 75.0), [track])
    st = behaviour.state
    assert st.mode is not AvoidanceMode.MISSION
    assert math.hypot(st.obstacle_north_m, st.obstacle_east_m) < 1.0


def test_command_is_kept_while_the_leg_being_rejoined_still_runs_into_the_post() -> None:
    # The demo's fourth post (at 80.4 s): 49 m before it and 11 m north of its westward
    # leg, out of view, the course latched at take-command (-78 deg) misses it by 21 m,
    # while the mission, handed back, turns onto the leg and into the post. It handed
    # back there, took command again 0.6 s later on the other side and passed at 2.0 m.
    behaviour = _single()
    behaviour._origin = ORIGIN
    behaviour.mission_downloaded(_mission([(0.0, 250.0), (0.0, -250.0)]))
    _avoiding(behaviour, PassSide.RIGHT, 10.0, math.radians(-78.0))
    setpoint, reason = behaviour._decide(_own(10.0, 11.3, 49.1, -68.0), [])
    assert setpoint is not None, reason
    # Abeam, the leg leaves the post behind: handed back, not circled.
    setpoint, reason = behaviour._decide(_own(11.0, 14.0, -0.5, -90.0), [])
    assert setpoint is None and "passed" in reason


def test_a_post_taken_on_again_soon_after_keeps_its_side() -> None:
    behaviour = _single()
    assert isinstance(behaviour, SingleObstacleBehaviour)
    behaviour._released = (10.0, 0.0, 0.0, PassSide.RIGHT)
    own = _own(11.0, 16.0, 34.0, -85.0)
    track = TrackedObstacle(3, 11.0, math.hypot(16.0, 34.0), wrap_pi(
        math.atan2(-34.0, -16.0) - own.yaw_rad), 5.0, 1.0, 11.0, FrameObstacle(
        10.7, -0.6, -0.45, -0.2, 0.5, True, False, True, True, 40.0, 9000),
        math.inf, -math.inf, 0.01)
    assert behaviour._remembered_side(own, track) is PassSide.RIGHT
    assert behaviour._remembered_side(replace(own, time_s=25.0), track) is None


@pytest.mark.slow
def test_the_demo_flight_takes_command_once_a_post_and_keeps_them_clear() -> None:
    """`make demo` (single_obstacles as shipped) through its fourth post: with the
    threats along the legs it took command seven times in 81-109 s, handing back in
    front of a post and taking it on again on the other side, and kept 1.97 m."""
    result = fly_in_process(load_scenario(EXAMPLES / "single_obstacles.toml"),
                            duration_s=86.0, plots=False)
    rep = result.report
    events = rep["avoidance_events"]
    assert isinstance(events, list) and len(events) == 4, events
    assert failure_causes(rep, SafetyCriteria(required_clearance_m=4.0)) == []


@dataclasses.dataclass
class _Slipping(_Kinematic):
    """Flies 20 deg right of its nose (sideslip in gusts), GPS reporting that velocity."""

    slip_rad: float = math.radians(20.0)

    def step(self, roll_cmd: float | None, dt: float) -> None:
        course = self.yaw_rad + self.slip_rad
        self.north_m += self.airspeed_mps * math.cos(course) * dt
        self.east_m += self.airspeed_mps * math.sin(course) * dt

    def inputs(self, time_s: float) -> BehaviourInputs:
        base = super().inputs(time_s)
        pos = base.telemetry.position
        assert pos is not None
        course = self.yaw_rad + self.slip_rad
        v = (self.airspeed_mps * math.cos(course), self.airspeed_mps * math.sin(course), 0.0)
        tel = dataclasses.replace(base.telemetry, position=dataclasses.replace(
            pos, velocity_ned_mps=v))
        return dataclasses.replace(base, telemetry=tel)


def test_a_post_is_tracked_on_the_ground_velocity_through_sideslip() -> None:
    # Sweep run 001: in moderate gusts the nose flew 20 deg off the course; propagated on
    # airspeed along the nose (and the wind estimate), the post after the last corner was
    # placed 25 m from where it stood and the aircraft flew into it.
    post = Cylinder(150.0, 40.0, 5.0, 90.0)
    ac = _Slipping(yaw_rad=math.radians(-5.0))
    behaviour = _single()
    _watch(behaviour, World(obstacles=(post,)), ac, 4.0)
    track = behaviour.tracker.tracks()[0]
    dn, de = post.north_m - ac.north_m, post.east_m - ac.east_m
    assert abs(track.range_m - math.hypot(dn, de)) < 6.0
    assert abs(wrap_pi(track.bearing_rad - (math.atan2(de, dn) - ac.yaw_rad))) < math.radians(2.0)


def _pair_run_036(course_deg: float) -> tuple[VisionAvoidance, TrackedObstacle, OwnState]:
    """Sweep run 036 at 61.8 s (behaviour frame): passing the first post of a pair (its
    disc at 241 N 502 E) on its right at 20.7 m/s, the second post 30 m beyond it, at
    213 N 488 E, stands 74 m ahead, 12.7 deg left of the nose."""
    behaviour = _single()
    assert isinstance(behaviour, SingleObstacleBehaviour)
    behaviour.state = SupervisorState(AvoidanceMode.COASTING, PassSide.RIGHT, 241.0, 502.0,
                                      5.0, 61.5)
    behaviour._latched_course = math.radians(-176.0)
    yaw = math.radians(-166.0)
    own = OwnState(61.8, 287.0, 489.0, 40.0, yaw, 0.1, math.radians(course_deg), 20.7, 0.0)
    width = 2.0 * math.asin(5.0 / 74.0)
    bearing = math.radians(-12.7)
    patch = FrameObstacle(61.5, bearing - 0.5 * width, bearing + 0.5 * width, -0.1, 0.3,
                          False, False, False, False, 40.0, 900)
    second = TrackedObstacle(8, 61.8, 74.0, bearing, 5.0, 2.0, 61.5, patch, math.inf,
                             -math.inf, 0.01)
    return behaviour, second, own


def test_a_second_post_on_the_way_flown_is_answered_before_the_first_is_passed() -> None:
    # The held post's disc is 16 m off the course flown (-176 deg), the second post 3 m:
    # holding on to the first until it was handed back took the second on at 30 m, too
    # late to turn (contact at 65.1 s). It is answered now, on the side of the smaller
    # turn from the nose (it is left of it: passed on its right, a right turn).
    behaviour, second, own = _pair_run_036(-176.0)
    setpoint, reason = behaviour._decide(own, [second])
    st = behaviour.state
    assert setpoint is not None, reason
    assert math.hypot(st.obstacle_north_m - 213.0, st.obstacle_east_m - 488.0) < 3.0
    assert st.side is PassSide.RIGHT and setpoint.roll_rad > 0.0


def test_the_held_post_is_kept_while_the_way_flown_still_runs_into_it() -> None:
    # The same, flying 12 deg further left (-188 deg): both posts stand on the course (the
    # first's disc 6 m off it, the second's 12 m); the nearer, held one keeps command.
    behaviour, second, own = _pair_run_036(-188.0)
    behaviour._decide(own, [second])
    st = behaviour.state
    assert math.hypot(st.obstacle_north_m - 241.0, st.obstacle_east_m - 502.0) < 1.0


def _post_track(track_id: int, time_s: float, range_m: float, bearing_deg: float
                ) -> TrackedObstacle:
    width = 2.0 * math.asin(5.0 / range_m)
    bearing = math.radians(bearing_deg)
    patch = FrameObstacle(time_s - 0.2, bearing - 0.5 * width, bearing + 0.5 * width, -0.1, 0.3,
                          False, False, False, False, 40.0, 900)
    return TrackedObstacle(track_id, time_s, range_m, bearing, 5.0, 2.0, time_s - 0.2, patch,
                           math.inf, -math.inf, 0.01)


def test_a_second_post_taken_on_while_passing_the_first_is_passed_on_the_same_side() -> None:
    # Sweep run 025 at 93.6 s (behaviour frame), the law flown on the ground course: the
    # first post of a pair (disc 246 N 12 E) held on its left at 27 m/s, the second
    # (275 N -3 E), 31 m beyond it and 14 m west, on the course 80 m ahead, 5 deg left of
    # the nose. The smaller turn passed it on its right, between the two posts, and the
    # first was then passed at 3.5 m; kept on the first's side, the pair is gone round.
    behaviour = _single()
    assert isinstance(behaviour, SingleObstacleBehaviour)
    behaviour.state = SupervisorState(AvoidanceMode.AVOIDING, PassSide.LEFT, 246.0, 11.7,
                                      5.0, 93.5)
    behaviour._latched_course = math.radians(0.0)
    course = math.radians(25.3)
    own = OwnState(93.62, 198.9, -27.4, 40.0, math.radians(23.0), 0.1, course, 27.1, 0.0,
                   (29.0 * math.cos(course), 29.0 * math.sin(course)))
    first, second = _post_track(18, 93.62, 61.2, 16.6), _post_track(15, 93.62, 80.2, -5.0)
    setpoint, reason = behaviour._decide(own, [first, second])
    st = behaviour.state
    assert setpoint is not None, reason
    assert math.hypot(st.obstacle_north_m - 275.2, st.obstacle_east_m + 2.6) < 3.0
    assert st.side is PassSide.LEFT and setpoint.roll_rad < 0.0


def _pair_at(along_m: tuple[float, float], across_m: tuple[float, float]
             ) -> tuple[VisionAvoidance, OwnState, list[TrackedObstacle]]:
    """A two_obstacles behaviour flying north at 22 m/s and the tracks of two posts at
    (along, across) metres from the aircraft, nearest first."""
    behaviour = create_behaviour(GcsConfig(behaviour="two_obstacles", gains=dict(GAINS)))
    assert isinstance(behaviour, VisionAvoidance)
    own = OwnState(10.0, 0.0, 0.0, 40.0, 0.0, 0.0, 0.0, 22.0, 0.0, (22.0, 0.0))
    tracks = [_post_track(k, 10.0, math.hypot(a, c), math.degrees(math.atan2(c, a)))
              for k, (a, c) in enumerate(zip(along_m, across_m, strict=True))]
    return behaviour, own, sorted(tracks, key=lambda t: t.range_m)


@pytest.mark.parametrize(("along_m", "across_m", "paired"), [
    ((50.0, 66.0), (-23.5, 23.5), True),  # the example's pair: 37 m between the surfaces
    ((50.0, 70.0), (-4.0, 4.5), False),  # run 034: 22 m apart, staggered, none open across
    ((50.0, 60.0), (-12.0, 13.0), False),  # 15 m across: under twice the margin and an error
])
def test_a_pair_is_flown_between_only_where_the_opening_across_the_course_is_wide(
        along_m: tuple[float, float], across_m: tuple[float, float], paired: bool) -> None:
    # Sweep run 034 (two_obstacles): three posts nearly in line; the law of seed 3.3 threaded
    # two of them, 12 m apart on the diagonal and overlapping across the course, at an
    # acute angle: a contact. Run 002 passed 1.63 m from a post through a 15.6 m gap.
    behaviour, own, tracks = _pair_at(along_m, across_m)
    _, reason = behaviour._decide(own, tracks)
    assert reason.startswith("between two obstacles") is paired, reason


def _two_obstacles_example() -> VisionAvoidance:
    """A two_obstacles behaviour with the example's gains (320 px, 80 deg, 40 deg of roll)."""
    scenario = load_scenario(EXAMPLES / "two_obstacles.toml")
    assert scenario.gcs is not None
    behaviour = create_behaviour(GcsConfig(behaviour="two_obstacles",
                                           gains=dict(scenario.gcs.gains)))
    assert isinstance(behaviour, SingleObstacleBehaviour)
    return behaviour


def _flying(time_s: float, north_m: float, east_m: float, yaw_rad: float, course_rad: float,
            airspeed_mps: float, ground_ne_mps: tuple[float, float]) -> OwnState:
    return OwnState(time_s, north_m, east_m, 40.0, yaw_rad, 0.1, course_rad, airspeed_mps, 0.0,
                    ground_ne_mps)


def _taking_command(roll_rad: float, own: OwnState,
                   posts: list[tuple[float, float]]) -> SupervisorState:
    """The state a two_obstacles behaviour (the example's gains) takes command in, rolled
    `roll_rad`, given the tracks of posts at (range, bearing rad)."""
    behaviour = _two_obstacles_example()
    assert isinstance(behaviour, SingleObstacleBehaviour)
    behaviour._roll_rad = roll_rad
    tracks = [_post_track(k, own.time_s, range_m, math.degrees(bearing_rad))
              for k, (range_m, bearing_rad) in enumerate(posts)]
    setpoint, reason = behaviour._decide(own, tracks)
    assert setpoint is not None, reason
    return behaviour.state


def test_posts_in_line_on_the_turn_flown_are_passed_on_the_side_of_the_smaller_turn() -> None:
    # two_obstacles seed-2 run 057 at its take-command (0.42 s): three posts in line 23 m
    # left, rolled 24 deg left toward the first waypoint. Judged across the chord to the
    # turn's point nearest the first post, the second looked 15 m right of it: the first was
    # passed on its left, across its front (a 64 deg turn), and hit at 4.0 s. Across the
    # course flown there they are in line: the smaller turn, right of the first.
    state = _taking_command(-0.4157, _flying(0.42, 9.21, 2.84, 0.2268, 0.2799, 20.15,
                                             (24.04, 6.91)),
                            [(88.3, -0.5166), (162.2, -0.3872), (219.0, -0.2561)])
    assert math.hypot(state.obstacle_north_m - 93.8, state.obstacle_east_m + 22.4) < 3.0
    assert state.side is PassSide.RIGHT


def test_a_post_is_not_passed_on_the_side_of_a_nearer_neighbour_too_close_across() -> None:
    # Seed-3 run 019 at 5.2 s: the post on the way 148 m ahead, a nearer one 70 m ahead and
    # 21 m left of it across the way. The smaller turn passed the far post on its left,
    # between the two (11 m between the surfaces), and the aircraft hit it at 9.5 s.
    state = _taking_command(0.0173, _flying(5.18, 171.24, -3.65, -0.0668, -0.0311, 26.99,
                                            (34.34, -1.07)), [(70.0, -0.2194), (148.4, 0.0712)])
    assert math.hypot(state.obstacle_north_m - 319.7, state.obstacle_east_m + 3.0) < 3.0
    assert state.side is PassSide.RIGHT


def test_the_neighbour_a_side_was_chosen_to_clear_is_taken_on_with_that_side() -> None:
    # Seed-4 run 075: two posts 39 m apart along the leg and 17 m across. The first is taken
    # on (4.1 s) on its left, away from the second. Handed back at 10.2 s, the second dead
    # ahead at 59 m (the turn back onto the leg points at it), it was taken on afresh on its
    # right, the smaller turn by 4 deg: across its front from 40 m west, and a contact.
    behaviour = _two_obstacles_example()
    assert isinstance(behaviour, SingleObstacleBehaviour)
    behaviour._roll_rad = -0.0576
    own = _flying(4.12, 106.89, 0.06, 0.4290, 0.0274, 21.91, (25.88, 0.71))
    first = [_post_track(4, 4.12, 150.0, math.degrees(-0.4835)),
             _post_track(5, 4.12, 190.7, math.degrees(-0.3826))]
    behaviour._decide(own, first)
    assert behaviour.state.side is PassSide.LEFT
    behaviour.state = SupervisorState()
    behaviour._roll_rad = 0.5724
    own = _flying(10.18, 257.19, -31.69, 0.8035, 0.2933, 22.43, (22.05, 6.66))
    setpoint, reason = behaviour._decide(own, [_post_track(5, 10.18, 59.1,
                                                           math.degrees(-0.0512))])
    assert setpoint is not None, reason
    assert math.hypot(behaviour.state.obstacle_north_m - 300.3,
                      behaviour.state.obstacle_east_m - 8.7) < 3.0
    assert behaviour.state.side is PassSide.LEFT and setpoint.roll_rad < 0.0


def _turn_radius_m(behaviour: VisionAvoidance, speed_mps: float) -> float:
    return speed_mps**2 / (9.80665 * math.tan(math.radians(behaviour.gains["roll_limit_deg"])))


@pytest.mark.parametrize(("outside_arc_m", "kept"), [(0.0, True), (30.0, False)])
def test_command_is_kept_while_the_mission_s_turn_back_runs_into_the_post(
        outside_arc_m: float, kept: bool) -> None:
    # Single_obstacles seed-2 run 057: the post passed and out of view, the aircraft flying
    # 85 deg off its leg; the ray along the leg missed the post by 30 m, and the mission,
    # handed back, turned back onto the leg at the roll limit and swept past it at 1.4 m.
    # Here: flying east, the leg due north, the post on the left turn's arc halfway round
    # (41 m east of the aircraft, the ray north misses it by that); 30 m outside the arc
    # the turn clears it and command is handed back.
    behaviour = _single()
    _avoiding(behaviour, PassSide.RIGHT, 10.0, 0.0)
    r = _turn_radius_m(behaviour, 22.0)
    arc = r + outside_arc_m
    behaviour.state = replace(behaviour.state, obstacle_north_m=r - arc * math.cos(math.pi / 4),
                              obstacle_east_m=arc * math.sin(math.pi / 4))
    setpoint, reason = behaviour._decide(_own(10.0, 0.0, 0.0, 90.0), [])
    assert (setpoint is not None) is kept, reason
    if not kept:
        assert "passed" in reason


def test_a_neighbour_on_the_side_the_held_post_is_passed_takes_the_pass_round_both() -> None:
    # Two_obstacles seed-3 run 084: two posts 14 m apart along the leg and 9 m across, the
    # farther tracked only while the nearer was being passed on the side toward it; holding
    # the nearer's edge turned the aircraft into the farther. Here: the held post 60 m
    # ahead, 8 m right of the course, passed on its left; the neighbour 75 m ahead, 10 m
    # left of it, 10 m between the surfaces across the line of sight.
    behaviour = _single()
    _avoiding(behaviour, PassSide.LEFT, 10.0, 0.0)
    behaviour.state = replace(behaviour.state, obstacle_north_m=60.0, obstacle_east_m=8.0)
    held = _post_track(1, 10.0, math.hypot(60.0, 8.0), math.degrees(math.atan2(8.0, 60.0)))
    neighbour = _post_track(2, 10.0, math.hypot(75.0, 10.0),
                            math.degrees(math.atan2(-10.0, 75.0)))
    setpoint, reason = behaviour._decide(_own(10.0, 0.0, 0.0, 0.0), [held, neighbour])
    st = behaviour.state
    assert setpoint is not None, reason
    assert math.hypot(st.obstacle_north_m - 75.0, st.obstacle_east_m + 10.0) < 3.0
    assert st.side is PassSide.LEFT and setpoint.roll_rad < 0.0


def test_a_new_pair_is_judged_across_the_course_flown_not_one_latched_by_a_single_pass(
        ) -> None:
    # Two_obstacles seed-4 run 046: along the course a single post's pass had latched, 30
    # deg off the track, posts 15 m apart across the track showed a 47 m opening, and the
    # law turned into the far one. Here: flying north, both posts left of the course (28
    # and 2 deg left of the nose, 40 and 85 m out); across a course latched 20 deg left
    # they stand either side with 22 m between the surfaces.
    behaviour = create_behaviour(GcsConfig(behaviour="two_obstacles", gains=dict(GAINS)))
    _avoiding(behaviour, PassSide.RIGHT, 10.0, math.radians(-20.0))
    behaviour.state = replace(behaviour.state, obstacle_north_m=-20.0, obstacle_east_m=15.0)
    tracks = [_post_track(1, 10.0, 40.0, -28.0), _post_track(2, 10.0, 85.0, -2.0)]
    _, reason = behaviour._decide(_own(10.0, 0.0, 0.0, 0.0), tracks)
    assert not reason.startswith("between two obstacles"), reason


@pytest.mark.parametrize(("after_s", "kept"), [(1.0, True), (11.0, False)])
def test_a_post_the_border_turn_answered_is_taken_on_when_the_way_back_runs_into_it(
        after_s: float, kept: bool) -> None:
    # Single_obstacles seed-1 run 086: joining a southward leg in a 22 deg crab, a post 4 m
    # off the leg is seen only cut by the left border, 84 m out; the border turn swings it
    # out of the view, and the mission, handed back, turned onto the leg and passed it at
    # 1.2 m, the post never seen whole. Remembered at its bound for 10 s, the post (its
    # stand-in 72 m out, on the leg) is taken on from memory, passed on its right.
    behaviour = _single()
    assert isinstance(behaviour, SingleObstacleBehaviour)
    behaviour._origin = ORIGIN
    behaviour.mission_downloaded(_mission([(500.0, 0.0), (-500.0, 0.0)]))
    course = math.radians(-140.0)
    ground = (22.0 * math.cos(course), 22.0 * math.sin(course))
    own = OwnState(10.0, 72.0, 40.0, 40.0, math.radians(-118.0), 0.1, course, 22.0, 0.0, ground)
    behaviour._last_frame_obstacles = [FrameObstacle(
        9.7, math.radians(-35.0), math.radians(-27.0), -0.3, 0.4, True, False, True, True,
        40.0, 900)]
    setpoint, reason = behaviour._decide(own, [])
    assert setpoint is not None and reason.startswith("post cut by the image border"), reason
    behaviour._last_frame_obstacles = []
    course = math.radians(-120.0)
    ground = (22.0 * math.cos(course), 22.0 * math.sin(course))
    later = OwnState(10.0 + after_s, 60.0, 25.0, 40.0, math.radians(-100.0), 0.1, course, 22.0,
                     0.0, ground)
    setpoint, reason = behaviour._decide(later, [])
    assert (setpoint is not None) is kept, reason
    if kept:
        st = behaviour.state
        assert st.side is PassSide.RIGHT
        assert math.hypot(st.obstacle_north_m - 10.5, st.obstacle_east_m - 3.1) < 3.0


def test_a_neighbour_off_the_way_flown_leaves_the_held_post_held() -> None:
    # Single_obstacles seed-1 run 047: two posts 33 m apart along the leg, 5 m across; the
    # second, on the held side but off the course, was taken on along that course, handed
    # back at once as clear, and the first was forgotten with it (a contact at 12.2 s).
    # Here the posts of the test above, flying 20 deg right: the held post still on the
    # course (13 m off it), the neighbour 35 m off it, no turn, no mission.
    behaviour = _single()
    _avoiding(behaviour, PassSide.LEFT, 10.0, math.radians(20.0))
    behaviour.state = replace(behaviour.state, obstacle_north_m=60.0, obstacle_east_m=8.0)
    tracks = [_post_track(k, 10.0, math.hypot(n, e), math.degrees(math.atan2(e, n)) - 20.0)
              for k, (n, e) in enumerate([(60.0, 8.0), (75.0, -10.0)])]
    setpoint, reason = behaviour._decide(_own(10.0, 0.0, 0.0, 20.0), tracks)
    st = behaviour.state
    assert setpoint is not None, reason
    assert math.hypot(st.obstacle_north_m - 60.0, st.obstacle_east_m - 8.0) < 3.0


@pytest.mark.parametrize(("north_m", "east_m", "course_deg", "after_s", "roll_deg"), [
    (12.0, 45.0, -60.0, 0.0, 0.0),  # the course clears the lost post: wings level
    (12.0, 45.0, -100.0, 0.0, 40.0),  # the course runs into it: the roll limit away
    (12.0, 45.0, -60.0, 10.5, None),  # remembered too long ago: the mission flies
    (45.0, -12.0, -60.0, 3.0, None),  # past it, the way back onto the leg clears it
])
def test_a_post_lost_while_the_way_back_runs_into_it_is_held_off_that_way(
        north_m: float, east_m: float, course_deg: float, after_s: float,
        roll_deg: float | None) -> None:
    # Single_obstacles seed-2 run 088: a post 3 m off a westward leg, passed on its right,
    # lost out of the view's left side 65 m out; the coast timeout handed back 46 m from it,
    # and the mission's turn toward the next waypoint swept past it at 3.5 m. Here: the
    # leg along north 0, the post 3 m north of it at east 0, last seen 2.5 s before the
    # hand-back, the aircraft 12 m north and 45 m east of the post.
    behaviour = _single()
    assert isinstance(behaviour, SingleObstacleBehaviour)
    behaviour._origin = ORIGIN
    behaviour.mission_downloaded(_mission([(0.0, 500.0), (0.0, -500.0)]))
    _avoiding(behaviour, PassSide.RIGHT, 10.0, math.radians(-60.0))
    behaviour.state = replace(behaviour.state, obstacle_north_m=3.0, obstacle_east_m=0.0,
                              last_seen_s=7.5)

    def flying(time_s: float, n: float, e: float, course: float) -> OwnState:
        ground = (22.0 * math.cos(course), 22.0 * math.sin(course))
        return OwnState(time_s, n, e, 40.0, course, 0.1, course, 22.0, 0.0, ground)

    setpoint, reason = behaviour._decide(flying(10.0, 12.0, 45.0, math.radians(-60.0)), [])
    assert setpoint is not None and reason.startswith("post lost on the way back"), reason
    setpoint, reason = behaviour._decide(
        flying(10.0 + after_s, north_m, east_m, math.radians(course_deg)), [])
    if roll_deg is None:
        assert setpoint is None, reason
    else:
        assert setpoint is not None, reason
        assert math.degrees(setpoint.roll_rad) == pytest.approx(roll_deg)


@pytest.mark.parametrize(("looked_at", "after_s", "kept"), [
    (False, 3.0, True),  # out of the view, on the course: taken on from memory
    (False, 11.0, False),  # remembered too long ago
    (True, 3.0, False),  # seen in the view with no track there: not where it was
])
def test_a_post_that_left_the_view_before_it_was_taken_on_is_answered_from_memory(
        looked_at: bool, after_s: float, kept: bool) -> None:
    # Single_obstacles seed-2 run 053: crabbing 33 deg in an 8 m/s crosswind, the post on
    # the ground track stood beyond the half view; tracked from 216 m, it left the view at
    # 150 m and was hit, never answered. Here: flying north with the nose 36 deg right,
    # the post 150 m ahead and 3 m right of the track, its whole disc left of the view.
    behaviour = _single()
    assert isinstance(behaviour, SingleObstacleBehaviour)

    def flying(time_s: float, north_m: float, yaw_deg: float) -> OwnState:
        return OwnState(time_s, north_m, 0.0, 40.0, math.radians(yaw_deg), 0.1, 0.0, 22.0, 0.0,
                        (22.0, 0.0))

    bearing_deg = math.degrees(math.atan2(3.0, 150.0)) - 36.0
    setpoint, reason = behaviour._decide(
        flying(10.0, 0.0, 36.0), [_post_track(4, 10.0, math.hypot(150.0, 3.0), bearing_deg)])
    assert setpoint is None, reason  # beyond the take-command gate
    behaviour._decide(flying(10.2, 4.4, 36.0), [])  # the track is dropped
    if looked_at:
        behaviour._decide(flying(11.0, 22.0, 0.0), [])
    setpoint, reason = behaviour._decide(flying(10.0 + after_s, 66.0, 36.0), [])
    assert (setpoint is not None) is kept, reason
    if kept:
        st = behaviour.state
        assert math.hypot(st.obstacle_north_m - 150.0, st.obstacle_east_m - 3.0) < 3.0


def test_a_remembered_post_behind_the_beam_on_the_next_leg_is_not_a_sighting() -> None:
    # Single_obstacles seed-1 run 077: a post on the leg after the corner, 256 m away and
    # 90 deg off the nose, was remembered as it left the view; its sighting from memory
    # had both edges past 90 deg, the law refused it, and the aircraft flew wings level
    # and climbing for 6 s. Here: flying north, the post 10 m behind the beam and 60 m
    # right, on an eastward leg the aircraft has not yet reached abeam it.
    behaviour = _single()
    assert isinstance(behaviour, SingleObstacleBehaviour)
    behaviour._origin = ORIGIN
    behaviour.mission_downloaded(_mission([(-10.0, -500.0), (-10.0, 500.0)]))
    behaviour._unseen_posts = [(9.0, -10.0, 60.0)]
    own = OwnState(10.0, 0.0, 0.0, 40.0, 0.0, 0.1, 0.0, 22.0, 0.0, (22.0, 0.0))
    assert behaviour._memory_sighting(own, -10.0, 60.0) is None
    setpoint, reason = behaviour._decide(own, [])
    assert setpoint is None and not reason.startswith("law refused"), reason
