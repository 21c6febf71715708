"""Variable-altitude decision layer: seed Algorithm 2 and the pitch law of eq 3.24-3.27.

Vertical geometry (3.24): with angle of attack ~ 0 the flight path follows the pitch, and
the vertical angle eta_theta from the optical axis to the gap midpoint m obeys
    eta_theta_dot = -theta_dot + V/rho_m sin(eta_theta),
positive when m is above the axis. Law (3.26): theta_dot = V/rho_m sin(eta_theta) +
k3 eta_theta. With W = eta_theta^2 / 2, W_dot = eta_theta eta_theta_dot (erratum 3.25: no
1/2) = -k3 eta_theta^2 (erratum 3.27: the sign is lost in the print), so eta_theta -> 0
(Theorem 3.3.2) while the commanded pitch stays inside its limits.

Algorithm 2 scans several lines at different elevations (angles above the horizontal;
the level line is 0). The collision flag is raised by lines near the aircraft's altitude
(|elevation| <= path_band_rad) whose obstacles block the current path: the seed's "in
current path" for a constant-altitude mission. Every line then offers the gaps of
Algorithm 1 (pseudo-obstacles included); a gap costs 2 |theta_mi| + |eta_mi|, theta_mi
being the line's elevation, i.e. the flight path angle that reaches that altitude (the
seed writes 2 theta + eta without absolute values, which would favour diving and
turning left). Gaps steeper than the climb or dive limit are refused. When nothing
fits, the layer returns the seed's fallback: maximum roll and maximum climb.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

from guidance.decision_2d import (
    DecisionConfig,
    DecisionMode,
    Gap,
    ScanLine,
    choose_gap,
    fallback_roll_rad,
    find_obstacles,
    gaps_between,
    path_blocked,
    with_pseudo_obstacles,
)
from guidance.messages import AttitudeSetpoint, EdgeEstimate, require_finite, require_positive
from guidance.two_obstacles import TwoObstacleGains, two_obstacle_command
from vision.messages import GRAVITY_MPS2


@dataclass(frozen=True)
class PitchGains:
    """k3 of eq 3.26 (1/s) and the pitch limits the setpoints are clipped to."""

    k3_per_s: float = 0.8
    max_climb_rad: float = math.radians(15.0)
    max_dive_rad: float = math.radians(10.0)
    min_range_m: float = 1.0

    def __post_init__(self) -> None:
        for name in ("k3_per_s", "max_climb_rad", "max_dive_rad", "min_range_m"):
            require_positive(name, getattr(self, name))
        if self.max_climb_rad >= math.pi / 2 or self.max_dive_rad >= math.pi / 2:
            raise ValueError("max_climb_rad and max_dive_rad must be < pi/2")


def pitch_rate_radps(
    range_m: float, eta_theta_rad: float, airspeed_mps: float, gains: PitchGains
) -> float:
    """theta_dot of eq 3.26: V/rho_m sin(eta_theta) + k3 eta_theta (range floored)."""
    require_finite("range_m", range_m)
    require_finite("eta_theta_rad", eta_theta_rad)
    require_positive("airspeed_mps", airspeed_mps)
    rho = max(range_m, gains.min_range_m)
    return airspeed_mps / rho * math.sin(eta_theta_rad) + gains.k3_per_s * eta_theta_rad


def pitch_setpoint_rad(
    pitch_rad: float,
    range_m: float,
    eta_theta_rad: float,
    airspeed_mps: float,
    dt_s: float,
    gains: PitchGains,
) -> float:
    """Next pitch setpoint: pitch + theta_dot dt (eq 3.26), clipped to [-dive, climb]."""
    require_finite("pitch_rad", pitch_rad)
    require_positive("dt_s", dt_s)
    rate = pitch_rate_radps(range_m, eta_theta_rad, airspeed_mps, gains)
    return min(max(pitch_rad + rate * dt_s, -gains.max_dive_rad), gains.max_climb_rad)


@dataclass(frozen=True)
class Decision3DConfig:
    """Algorithm 1's data, the pitch law's gains and the band of lines that define 'path'."""

    plane: DecisionConfig = field(default_factory=DecisionConfig)
    pitch: PitchGains = PitchGains()
    path_band_rad: float = math.radians(3.0)

    def __post_init__(self) -> None:
        require_positive("path_band_rad", self.path_band_rad)


@dataclass(frozen=True)
class Decision3D:
    """Outcome of Algorithm 2. setpoint is None in MISSION.

    In GAP, line_elevation_rad is the chosen line and eta_theta_rad the vertical angle
    from the optical axis to its midpoint; NO_GAP carries maximum roll and climb.
    """

    mode: DecisionMode
    setpoint: AttitudeSetpoint | None
    gap: Gap | None
    line_elevation_rad: float | None
    eta_theta_rad: float | None
    cost: float | None
    acos_clamped: bool = False


def gap_cost(line_elevation_rad: float, midpoint_bearing_rad: float) -> float:
    """Cost of Algorithm 2 line 18: 2 |theta_mi| + |eta_mi| (pitch costs twice heading)."""
    return 2.0 * abs(line_elevation_rad) + abs(midpoint_bearing_rad)


def decide_3d(
    lines: Sequence[ScanLine],
    path_bearing_rad: float,
    pitch_rad: float,
    airspeed_mps: float,
    dt_s: float,
    config: Decision3DConfig,
    law_gains: TwoObstacleGains,
) -> Decision3D:
    """Seed Algorithm 2 over scan lines at several elevations: roll and pitch setpoints.

    pitch_rad is the current pitch (the optical axis' elevation with alpha ~ 0); dt_s the
    step over which the pitch rate of eq 3.26 is integrated into a setpoint.
    """
    if not lines:
        raise ValueError("decide_3d needs at least one scan line")
    require_finite("path_bearing_rad", path_bearing_rad)
    plane, pitch_gains = config.plane, config.pitch
    collision = any(
        abs(line.elevation_rad) <= config.path_band_rad
        and path_blocked(line, plane.safe_distance_m, path_bearing_rad, plane.path_clearance_m)
        for line in lines
    )
    if not collision:
        return Decision3D(DecisionMode.MISSION, None, None, None, None, None)

    best: tuple[float, Gap, ScanLine] | None = None
    for line in lines:
        if not -pitch_gains.max_dive_rad <= line.elevation_rad <= pitch_gains.max_climb_rad:
            continue
        obstacles = find_obstacles(line, plane.safe_distance_m)
        if obstacles:
            candidates = gaps_between(with_pseudo_obstacles(obstacles, plane.pseudo_offset_m))
            found = choose_gap(candidates, plane)
        else:
            found = _open_sky_gap(path_bearing_rad, plane.safe_distance_m)
        if found is None:
            continue
        cost = gap_cost(line.elevation_rad, found.midpoint_bearing_rad)
        if best is None or cost < best[0]:
            best = (cost, found, line)

    if best is None:
        level = min(lines, key=lambda ln: abs(ln.elevation_rad))
        obstacles = find_obstacles(level, plane.safe_distance_m)
        roll = fallback_roll_rad(obstacles, plane.roll_limit_rad)
        setpoint = AttitudeSetpoint(roll, pitch_gains.max_climb_rad)
        return Decision3D(DecisionMode.NO_GAP, setpoint, None, None, None, None)

    cost, gap, line = best
    # alpha ~ 0 (seed 3.3.1): the optical axis points along the flight path at pitch_rad
    eta_theta = line.elevation_rad - pitch_rad
    pitch_cmd = pitch_setpoint_rad(
        pitch_rad, gap.midpoint_range_m, eta_theta, airspeed_mps, dt_s, pitch_gains
    )
    if gap.width_m == math.inf:
        roll, clamped = 0.0, False
    else:
        cmd = two_obstacle_command(gap.left, gap.right, law_gains)
        roll, clamped = cmd.roll_rad, cmd.acos_clamped
    roll = min(max(roll, -plane.roll_limit_rad), plane.roll_limit_rad)
    return Decision3D(
        DecisionMode.GAP,
        AttitudeSetpoint(roll, pitch_cmd),
        gap,
        line.elevation_rad,
        eta_theta,
        cost,
        acos_clamped=clamped,
    )


def _open_sky_gap(path_bearing_rad: float, range_m: float) -> Gap:
    """A line with no obstacle: an unbounded gap on the mission's bearing at range_m."""
    edge = EdgeEstimate(range_m, path_bearing_rad)
    return Gap(edge, edge, math.inf, path_bearing_rad, range_m)


def floor_flight_path_rad(altitude_m: float, floor_m: float, time_constant_s: float,
                          airspeed_mps: float) -> float:
    """The steepest descent a floor allows: the flight-path angle of h_dot = -(h - f) / T.

    A daemon's altitude floor (`gcs.safety_floor`) trips when h + L h_dot < f, L its look-ahead.
    Descending on h_dot = -(h - f) / T gives h(t) = f + (h0 - f) exp(-t / T), and then
    h + L h_dot = f + (h - f)(1 - L / T) >= f for every T >= L: the floor never trips and the
    aircraft still closes on any target above f. 0 at or below the floor (no forced climb).
    """
    require_positive("time_constant_s", time_constant_s)
    require_positive("airspeed_mps", airspeed_mps)
    sink = max(altitude_m - floor_m, 0.0) / time_constant_s
    return -math.asin(min(sink / airspeed_mps, 1.0))


def descent_distance_m(altitude_m: float, target_m: float, floor_m: float,
                       time_constant_s: float, airspeed_mps: float, max_dive_rad: float,
                       ground_speed_mps: float | None = None) -> float:
    """Distance flown over the ground from altitude_m down to target_m at the steeper of the
    dive limit and the floor's law (`floor_flight_path_rad`): h_dot = -min(V sin(dive),
    (h - f) / T), V the airspeed.

    Above h_s = f + T V sin(dive) the dive limit binds (straight line), below it the
    exponential: t = T ln((h - f) / (target - f)). The sink is set by the airspeed, the
    distance by the ground speed toward the obstacle (the airspeed when None): in a steady
    wind x = v_g t, and a tailwind of w stretches the distance by (V + w) / V. inf for a
    target at or under the floor, 0 for a target at or above the altitude.
    """
    require_positive("time_constant_s", time_constant_s)
    require_positive("airspeed_mps", airspeed_mps)
    require_positive("max_dive_rad", max_dive_rad)
    if ground_speed_mps is not None:
        require_positive("ground_speed_mps", ground_speed_mps)
    if target_m >= altitude_m:
        return 0.0
    if target_m <= floor_m:
        return math.inf
    sink = airspeed_mps * math.sin(max_dive_rad)
    switch_m = floor_m + time_constant_s * sink
    t_s = 0.0
    h = altitude_m
    if h > switch_m:
        straight_to = max(switch_m, target_m)
        t_s += (h - straight_to) / sink
        h = straight_to
    if h > target_m:
        t_s += time_constant_s * math.log((h - floor_m) / (target_m - floor_m))
    return (airspeed_mps if ground_speed_mps is None else ground_speed_mps) * t_s


def dive_airspeed_mps(airspeed_mps: float, altitude_m: float, target_m: float) -> float:
    """The airspeed at target_m of a descent from altitude_m that holds the total energy:
    V^2 / 2 + g h constant, V_t = sqrt(V^2 + 2 g (h - h_t)) (V itself for a target at or
    above the altitude). The bound of a descent without drag: the throttle of GUIDED's energy
    hold (TECS) keeps the total energy, and the dives under a deck gained 4-5 m/s
    (underpass sweep run 050: 25.9 to 30.5 m/s over 18 m)."""
    require_positive("airspeed_mps", airspeed_mps)
    require_finite("altitude_m", altitude_m)
    require_finite("target_m", target_m)
    drop = max(altitude_m - target_m, 0.0)
    return math.sqrt(airspeed_mps * airspeed_mps + 2.0 * GRAVITY_MPS2 * drop)


def course_hold_roll_rad(course_rad: float, course_cmd_rad: float, airspeed_mps: float,
                         gain_per_s: float, roll_limit_rad: float) -> float:
    """Roll that turns the course onto course_cmd_rad at chi_dot = k (chi_cmd - chi): the
    coordinated turn chi_dot = g tan(phi) / V (seed eq 4.6) solved for phi, clamped to
    +-roll_limit_rad. Unclamped, the course error decays as exp(-k t) (tested by integration);
    clamped, the course still turns toward the command at the limit's rate."""
    require_positive("airspeed_mps", airspeed_mps)
    require_positive("gain_per_s", gain_per_s)
    require_positive("roll_limit_rad", roll_limit_rad)
    error = math.remainder(course_cmd_rad - course_rad, 2.0 * math.pi)
    roll = math.atan(airspeed_mps * gain_per_s * error / GRAVITY_MPS2)
    return min(max(roll, -roll_limit_rad), roll_limit_rad)
