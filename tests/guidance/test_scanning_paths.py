"""Scanning paths (seed 2.2): circle geometry, Theorem 2.2.2 transitions, Theorem 2.2.1 by
ray casting against sitl.raycast, escapes, and refusal of designs outside the theorem."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from guidance.scanning_paths import (
    ScanCircle,
    ScanningPath,
    ScanSpec,
    VerticalClearance,
    backtrack_escape,
    choose_escape_heading,
    circle_clearance_m,
    escape_path,
    free_escape_headings,
    guaranteed_radius_m,
    orbit_scan_arc,
    scan_bounds,
    scanning_path,
    tops_in_band,
    transition_candidates,
    transition_circle_seed,
)
from sitl.raycast import obstacle_ray_distances
from sitl.world import Cylinder, World

R = 30.0


def _spec(n: int = 2, psi_deg: float = 60.0, slack: float = 1.0) -> ScanSpec:
    psi = math.radians(psi_deg)
    return ScanSpec(R, psi, n, slack * scan_bounds(R, psi, n, 1.0).min_laser_range_m)


def _dense(path: ScanningPath, step_m: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    s = np.arange(0.0, path.length_m, step_m)
    return s, path.poses_at_distances(s)


def test_regular_circles_follow_seed_spacing_and_offset() -> None:
    spec = _spec()
    path = scanning_path(np.array([[0.0, 0.0], [800.0, 0.0]]), spec)
    c = np.array([circle.centre for circle in path.circles])
    assert np.allclose(np.diff(c[:, 0]), 2.0 * R * math.sin(spec.max_deviation_rad))
    assert np.allclose(np.abs(c[:, 1]), R * math.cos(spec.max_deviation_rad))
    n = 4
    assert np.allclose(c[n:, 0] - c[:-n, 0], 2.0 * n * R * math.sin(spec.max_deviation_rad))


@pytest.mark.parametrize("waypoints", [
    [[0.0, 0.0], [800.0, 0.0]],
    [[0.0, 0.0], [500.0, 0.0], [500.0, 400.0]],
    [[0.0, 0.0], [400.0, 100.0], [300.0, 500.0], [-100.0, 600.0]],
    [[0.0, 0.0], [400.0, 0.0], [0.0, 30.0]],
])
def test_consecutive_circles_touch_and_turn_opposite_ways(waypoints: list[list[float]]) -> None:
    path = scanning_path(np.array(waypoints), _spec())
    for a, b in zip(path.circles[:-1], path.circles[1:], strict=True):
        assert math.dist(a.centre, b.centre) == pytest.approx(2.0 * R, abs=1e-9)
        assert a.direction == -b.direction
    for arc, nxt in zip(path.arcs[:-1], path.arcs[1:], strict=True):
        assert math.dist(arc.end_ne, nxt.start_ne) < 1e-6
        mid = 0.5 * (arc.circle.centre + nxt.circle.centre)
        assert math.dist(arc.end_ne, mid) < 1e-6


@pytest.mark.parametrize("waypoints", [
    [[0.0, 0.0], [500.0, 0.0], [500.0, 400.0]],
    [[0.0, 0.0], [400.0, 100.0], [300.0, 500.0], [-100.0, 600.0]],
])
def test_path_is_continuous_in_heading_and_turns_at_radius_r(waypoints: list[list[float]]) -> None:
    path = scanning_path(np.array(waypoints), _spec())
    _s, poses = _dense(path)
    step = np.diff(poses[:, :2], axis=0)
    dist = np.hypot(step[:, 0], step[:, 1])
    assert np.all(dist <= 0.05 + 1e-9)
    motion = np.arctan2(step[:, 1], step[:, 0])
    assert np.max(np.abs(np.angle(np.exp(1j * (motion - poses[:-1, 2]))))) < 0.05 / R
    rate = np.abs(np.angle(np.exp(1j * np.diff(poses[:, 2])))) / 0.05
    # A sample straddling a switch sees part of each turn, so it turns less, never more.
    assert np.all(rate <= (1.0 + 1e-6) / R)
    assert np.mean(np.isclose(rate, 1.0 / R, rtol=1e-6)) > 0.99


def test_heading_stays_within_max_deviation_on_a_straight_leg() -> None:
    spec = _spec(psi_deg=50.0)
    path = scanning_path(np.array([[0.0, 0.0], [0.0, 900.0]]), spec)
    _, poses = _dense(path)
    dev = np.abs(np.angle(np.exp(1j * (poses[:, 2] - 0.5 * math.pi))))
    assert dev.max() == pytest.approx(spec.max_deviation_rad, abs=1e-6)
    tangent_points = np.array([a.start_ne for a in path.arcs])
    assert np.allclose(tangent_points[:, 0], 0.0, atol=1e-9)


@settings(max_examples=100, deadline=None)
@given(
    x=st.floats(0.0, 60.0),
    theta=st.floats(-1.4, 1.4),
    psi=st.floats(0.3, 1.5),
)
def test_seed_transition_formula_matches_world_construction(
    x: float, theta: float, psi: float
) -> None:
    spec = ScanSpec(R, psi, 1, 1.0, require_detection_guarantee=False)
    # Circle a at the origin, left of a northbound path (v = east points towards the path).
    a = ScanCircle(0.0, 0.0, -1)
    corner = np.array([x, R * math.cos(psi)])
    world = transition_candidates(a, corner, theta, spec)
    seed = transition_circle_seed(x, theta, R, psi)
    assert len(world) == len(seed)
    got = sorted((b.north_m, b.east_m) for b in world)
    want = sorted(seed)
    assert np.allclose(got, want, atol=1e-7)
    for b in world:
        assert math.dist(b.centre, a.centre) == pytest.approx(2.0 * R)
        rel = b.centre - corner
        off = -rel[0] * math.sin(theta) + rel[1] * math.cos(theta)
        assert off == pytest.approx(R * math.cos(psi), abs=1e-7)
        assert b.direction == 1


def test_circles_after_a_corner_sit_on_the_new_leg() -> None:
    spec = _spec()
    wps = np.array([[0.0, 0.0], [500.0, 0.0], [500.0, 400.0]])
    path = scanning_path(wps, spec)
    last = [c for c in path.circles if c.east_m > 150.0]
    assert last
    for c in last:
        assert abs(c.north_m - 500.0) == pytest.approx(R * math.cos(spec.max_deviation_rad))
        assert (c.north_m > 500.0) == (c.direction == -1)
    assert path.arcs[-1].end_ne[1] >= 400.0


def _scan_fraction(path: ScanningPath, arc_index: int, target: ScanCircle, laser_m: float) -> float:
    ang = np.linspace(0.0, 2.0 * math.pi, 120, endpoint=False)
    pts = target.centre + R * np.column_stack([np.cos(ang), np.sin(ang)])
    world = World(obstacles=tuple(Cylinder(float(p[0]), float(p[1]), 0.2, 100.0) for p in pts))
    s0 = path.arc_start_distances_m[arc_index]
    s = np.linspace(s0, s0 + path.arcs[arc_index].length_m, 4000)
    poses = path.poses_at_distances(s)
    origins = np.column_stack([poses[:, :2], np.full(s.size, -50.0)])
    beams = np.column_stack([np.cos(poses[:, 2]), np.sin(poses[:, 2]), np.zeros(s.size)])
    # Each pole is tested on its own (no occlusion): does any beam reach it within range?
    dist = obstacle_ray_distances(world, origins, beams)
    return float(np.mean(np.any(dist <= laser_m, axis=0)))


@pytest.mark.parametrize(("n", "psi_deg"), [(1, 50.0), (1, 70.0), (2, 60.0), (3, 35.0),
                                            (4, 45.0), (5, 30.0)])
def test_theorem_2_2_1_circle_n_ahead_is_fully_scanned_by_ray_casting(
    n: int, psi_deg: float
) -> None:
    spec = _spec(n, psi_deg)
    path = scanning_path(np.array([[0.0, 0.0], [3000.0, 0.0]]), spec)
    k = 6
    assert _scan_fraction(path, k, path.circles[k + n], spec.laser_range_m) == 1.0


@pytest.mark.parametrize(("n", "psi_deg"), [(1, 60.0), (2, 60.0), (3, 40.0)])
def test_laser_shorter_than_the_range_bound_leaves_part_unscanned(n: int, psi_deg: float) -> None:
    psi = math.radians(psi_deg)
    bound = scan_bounds(R, psi, n, 1.0).min_laser_range_m
    spec = ScanSpec(R, psi, n, 0.95 * bound, require_detection_guarantee=False)
    path = scanning_path(np.array([[0.0, 0.0], [3000.0, 0.0]]), spec)
    assert _scan_fraction(path, 6, path.circles[6 + n], spec.laser_range_m) < 1.0


@pytest.mark.parametrize(("n", "psi_deg"), [(1, 40.0), (3, 27.0), (2, 40.0)])
def test_deviation_below_the_angle_bound_leaves_part_unscanned(n: int, psi_deg: float) -> None:
    psi = math.radians(psi_deg)
    bounds = scan_bounds(R, psi, n, 1e4)
    assert not bounds.deviation_ok
    spec = ScanSpec(R, psi, n, 1e4, require_detection_guarantee=False)
    path = scanning_path(np.array([[0.0, 0.0], [3000.0, 0.0]]), spec)
    assert _scan_fraction(path, 6, path.circles[6 + n], 1e4) < 1.0


def test_even_n_uses_the_bound_of_n_minus_one() -> None:
    # The seed's atan(1/sqrt(2)) = 35.3 deg admits 40 deg for n = 2; ray casting above shows it
    # misses part of the circle, and the corrected bound refuses it.
    assert math.degrees(scan_bounds(R, 0.7, 2, 1e4).min_deviation_rad) == pytest.approx(45.0)
    assert math.degrees(scan_bounds(R, 0.7, 3, 1e4).min_deviation_rad) == pytest.approx(30.0)
    assert math.degrees(scan_bounds(R, 0.7, 4, 1e4).min_deviation_rad) == pytest.approx(30.0)


def test_spec_refuses_and_names_each_failing_bound() -> None:
    with pytest.raises(ValueError, match="angle bound"):
        ScanSpec(R, math.radians(30.0), 1, 1e4)
    with pytest.raises(ValueError, match="range bound"):
        ScanSpec(R, math.radians(60.0), 2, 50.0)
    with pytest.raises(ValueError, match=r"angle bound.*range bound"):
        ScanSpec(R, math.radians(30.0), 1, 10.0)
    bounds = scan_bounds(R, math.radians(60.0), 2, 50.0)
    assert bounds.deviation_ok and not bounds.range_ok and len(bounds.failures) == 1


@pytest.mark.parametrize("kwargs", [
    {"turn_radius_m": float("nan")},
    {"turn_radius_m": -1.0},
    {"max_deviation_rad": 2.0},
    {"max_deviation_rad": 0.0},
    {"circles_ahead": 0},
    {"laser_range_m": float("inf")},
])
def test_spec_rejects_bad_numbers(kwargs: dict[str, float]) -> None:
    base = {"turn_radius_m": R, "max_deviation_rad": 1.0, "circles_ahead": 2,
            "laser_range_m": 500.0}
    base.update(kwargs)
    with pytest.raises(ValueError):
        ScanSpec(**base)  # type: ignore[arg-type]


def test_scanning_path_rejects_bad_waypoints() -> None:
    spec = _spec()
    with pytest.raises(ValueError, match="identical"):
        scanning_path(np.array([[0.0, 0.0], [0.0, 0.0], [10.0, 0.0]]), spec)
    with pytest.raises(ValueError, match="finite"):
        scanning_path(np.array([[0.0, 0.0], [np.nan, 0.0]]), spec)
    with pytest.raises(ValueError):
        scanning_path(np.array([[0.0, 0.0]]), spec)


def test_backtrack_escape_stays_on_the_current_circle_then_weaves_back() -> None:
    spec = _spec()
    path = scanning_path(np.array([[0.0, 0.0], [800.0, 0.0]]), spec)
    arc = path.arcs[5]
    s0 = path.arc_start_distances_m[5] + 0.5 * arc.length_m
    pos = path.poses_at_distances(np.array([s0]))[0]
    esc = backtrack_escape(arc.circle, pos[:2], 0.0, spec, 300.0)
    assert esc.arcs[0].circle == arc.circle
    assert esc.arcs[0].start_heading_rad == pytest.approx(pos[2], abs=1e-9)
    _, poses = _dense(esc)
    assert poses[-1, 0] < pos[0] - 250.0
    tail = poses[poses[:, 0] < pos[0] - 100.0]
    dev = np.abs(np.angle(np.exp(1j * (tail[:, 2] - math.pi))))
    assert dev.max() <= spec.max_deviation_rad + 1e-6
    for a, b in zip(esc.circles[:-1], esc.circles[1:], strict=True):
        assert math.dist(a.centre, b.centre) == pytest.approx(2.0 * R)


def test_orbit_scan_arc_is_a_full_turn_back_to_the_start() -> None:
    spec = _spec()
    circle = ScanCircle(0.0, 0.0, 1)
    arc = orbit_scan_arc(circle, np.array([0.0, -R]), spec)
    assert arc.sweep_rad == pytest.approx(2.0 * math.pi)
    assert math.dist(arc.end_ne, arc.start_ne) < 1e-9


def test_choose_escape_heading_takes_the_nearest_free_sector() -> None:
    h = np.linspace(-math.pi, math.pi, 360, endpoint=False)
    ranges = np.full(h.size, np.nan)
    blocked = np.abs(h) < math.radians(70.0)
    ranges[blocked] = 40.0
    psi_m = math.radians(30.0)
    got = choose_escape_heading(h, ranges, 150.0, 0.0, psi_m)
    assert got is not None
    assert abs(got) == pytest.approx(math.radians(100.0), abs=math.radians(1.01))
    # A return beyond the laser range is no return: everything free, the desired heading wins.
    far = np.full(h.size, 200.0)
    assert choose_escape_heading(h, far, 150.0, 0.3, psi_m) == pytest.approx(0.3, abs=0.01)
    assert choose_escape_heading(h, np.full(h.size, 10.0), 150.0, 0.0, psi_m) is None


def test_choose_escape_heading_refuses_an_incomplete_sweep() -> None:
    h = np.linspace(0.0, math.pi, 100)
    with pytest.raises(ValueError, match="gap"):
        choose_escape_heading(h, np.full(h.size, np.nan), 150.0, 0.0, 0.5)


def test_escape_path_rejects_a_position_off_the_circle() -> None:
    with pytest.raises(ValueError, match="not on the circle"):
        escape_path(ScanCircle(0.0, 0.0, 1), np.array([0.0, 5.0]), 0.0, _spec(), 100.0)


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 100_000),
    psi=st.floats(0.8, 1.5),
)
def test_random_routes_with_legs_of_four_radii_give_a_tangent_continuous_path(
    seed: int, psi: float
) -> None:
    rng = np.random.default_rng(seed)
    turns = rng.uniform(-2.8, 2.8, 4)
    lengths = rng.uniform(4.0 * R, 12.0 * R, 5)
    headings = np.concatenate([[rng.uniform(-math.pi, math.pi)], turns]).cumsum()
    legs = lengths[:, None] * np.column_stack([np.cos(headings), np.sin(headings)])
    wps = np.vstack([[0.0, 0.0], legs.cumsum(axis=0)])
    path = scanning_path(wps, ScanSpec(R, psi, 1, 1e4))
    for a, b in itertools.pairwise(path.arcs):
        assert math.dist(a.end_ne, b.start_ne) < 1e-6
        assert math.dist(a.circle.centre, b.circle.centre) == pytest.approx(2.0 * R)
        heading_end = math.atan2(a.end_ne[1] - a.circle.east_m,
                                 a.end_ne[0] - a.circle.north_m) + a.circle.direction * math.pi / 2
        assert math.remainder(heading_end - b.start_heading_rad, 2 * math.pi) == pytest.approx(
            0.0, abs=1e-9)
    last = wps[-1] - wps[-2]
    assert float((np.array(path.arcs[-1].end_ne) - wps[-1]) @ last) >= -1e-9


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_free_escape_headings_are_free_sorted_by_offset_and_start_with_the_choice(
        seed: int) -> None:
    rng = np.random.default_rng(seed)
    h = np.sort(rng.uniform(-math.pi, math.pi, 200))
    h = np.concatenate([h, np.linspace(-math.pi, math.pi, 60, endpoint=False)])
    ranges = np.where(rng.random(h.size) < 0.1, rng.uniform(5.0, 140.0, h.size), np.nan)
    desired, psi_m = float(rng.uniform(-math.pi, math.pi)), math.radians(40.0)
    free = free_escape_headings(h, ranges, 120.0, desired, psi_m)
    hit = h[np.isfinite(ranges) & (ranges < 120.0)]
    for f in free:  # nothing answered inside the window of any heading returned
        assert np.all(np.abs(np.angle(np.exp(1j * (hit - f)))) > psi_m)
    off = [abs(math.remainder(f - desired, 2.0 * math.pi)) for f in free]
    assert off == sorted(off)
    first = choose_escape_heading(h, ranges, 120.0, desired, psi_m)
    assert (first is None) == (not free) and (first is None or first == free[0])


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10_000))
def test_circle_clearance_matches_dense_sampling_of_the_whole_circle(seed: int) -> None:
    rng = np.random.default_rng(seed)
    circle = ScanCircle(float(rng.uniform(-50, 50)), float(rng.uniform(-50, 50)), 1)
    pts = circle.centre + rng.uniform(-80.0, 80.0, (int(rng.integers(1, 20)), 2))
    phi = np.linspace(0.0, 2.0 * math.pi, 20_000, endpoint=False)
    ring = circle.centre + R * np.column_stack([np.cos(phi), np.sin(phi)])
    dense = min(float(np.hypot(*(ring - p).T).min()) for p in pts)
    assert circle_clearance_m(circle, R, pts) == pytest.approx(dense, abs=0.01)
    assert circle_clearance_m(circle, R, np.empty((0, 2))) == math.inf
    with pytest.raises(ValueError, match="finite"):
        circle_clearance_m(circle, R, np.array([[math.nan, 0.0]]))


def test_vertical_band_sums_the_airframe_the_altitude_error_and_the_beam_pitch() -> None:
    v = VerticalClearance(collision_radius_m=1.5, altitude_error_m=1.0,
                          beam_pitch_rad=math.radians(2.0), margin_m=0.5)
    low, high = v.band_m(35.0, 40.0, 150.0)
    assert low == pytest.approx(35.0 - 3.0)
    assert high == pytest.approx(40.0 + 150.0 * math.sin(math.radians(2.0)) + 1.5)
    tops = np.array([31.9, 32.0, 36.0, 45.0, 46.7, 46.8])
    assert tops_in_band(tops, (low, high)) == [1, 2, 3, 4]
    # A top above the band meets the beam pitched up at any range <= L; one below it stays
    # clear of the airframe at the lowest level flown.
    assert 150.0 * math.sin(v.beam_pitch_rad) + 40.0 + v.altitude_error_m < high
    assert 35.0 - v.altitude_error_m - v.collision_radius_m > low


@pytest.mark.parametrize("kwargs", [
    {"collision_radius_m": 0.0}, {"altitude_error_m": -1.0}, {"beam_pitch_rad": math.nan},
    {"beam_pitch_rad": 2.0}, {"margin_m": -0.1}])
def test_vertical_clearance_refuses_bad_numbers_by_name(kwargs: dict[str, float]) -> None:
    base = {"collision_radius_m": 1.5, "altitude_error_m": 1.0, "beam_pitch_rad": 0.01,
            "margin_m": 1.0}
    with pytest.raises(ValueError, match=next(iter(kwargs))):
        VerticalClearance(**{**base, **kwargs})
    with pytest.raises(ValueError, match="below"):
        VerticalClearance(**base).band_m(40.0, 35.0, 150.0)


@pytest.mark.parametrize("n,psi_deg,laser_m", [(1, 50.0, 150.0), (2, 50.0, 150.0),
                                               (3, 40.0, 300.0)])
def test_the_guaranteed_radius_is_where_the_range_bound_stops_holding(
        n: int, psi_deg: float, laser_m: float) -> None:
    r = guaranteed_radius_m(math.radians(psi_deg), n, laser_m)
    assert scan_bounds(0.999 * r, math.radians(psi_deg), n, laser_m).range_ok
    assert not scan_bounds(1.001 * r, math.radians(psi_deg), n, laser_m).range_ok
