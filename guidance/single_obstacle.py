"""Single-obstacle vision avoidance: the roll law of seed 3.2 and its take-command logic.

Geometry (seed eq 3.4-3.9, Fig 3.3). The obstacle is a cylinder of radius R; rho, eta are
range and bearing to its centre, and rho_hat, eta_hat those to the tangent point of the
edge being held, so that R = rho sin(eta - eta_hat) and rho_hat = rho cos(eta - eta_hat):
rho_hat is the tangent length sqrt(rho^2 - R^2). With psi_dot = g/V tan(phi),

    eta_hat_dot = V/rho_hat sin(eta_hat) - g/V tan(phi)             (3.8)
    rho_hat_dot = -V (cos(eta_hat) - R/rho_hat sin(eta_hat))        (3.9)

Law (3.10 / 3.11): phi = atan(V^2/(g rho_hat) sin(eta_hat) + V k/g (eta_hat - eta_d)) makes
W = (eta_hat - eta_d)^2 / 2 obey W_dot = -k (eta_hat - eta_d)^2 (the seed's "W_1" is W).
Theorem 3.2.1: rho_hat -> R tan(eta_d) and the aircraft circles the obstacle's centre at
rho = R sqrt(1 + tan^2 eta_d) = R / cos(eta_d). R is the cylinder's own radius (the
distance from its centre to the tangent point), not a radius seen in the image.

The law is odd in (eta_hat, eta_d): passing right of the obstacle is the same law with the
right edge and -eta_d, so the side to pass is a parameter, chosen by `SingleObstacleSupervisor`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from enum import Enum

from guidance.messages import (
    AttitudeSetpoint,
    EdgeEstimate,
    PassSide,
    require_finite,
    require_positive,
)
from vision.frames import wrap_pi

GRAVITY_MPS2 = 9.80665


@dataclass(frozen=True)
class SingleObstacleGains:
    """Gains and limits of the single-obstacle law (seed 3.2).

    k_per_s: convergence rate of eta_hat to eta_d (W_dot = -2 k W).
    edge_bearing_rad: |eta_d|, where the edge is held; must satisfy 0 < |eta_d| < eta_bar.
    half_fov_rad: eta_bar, half the camera's horizontal field of view.
    roll_limit_rad: symmetric roll saturation.
    min_range_m: floor applied to rho_hat so the V^2/(g rho_hat) term stays finite.
    """

    k_per_s: float = 0.5
    edge_bearing_rad: float = math.radians(25.0)
    half_fov_rad: float = math.radians(30.0)
    roll_limit_rad: float = math.radians(35.0)
    min_range_m: float = 1.0

    def __post_init__(self) -> None:
        require_positive("k_per_s", self.k_per_s)
        require_positive("edge_bearing_rad", self.edge_bearing_rad)
        require_positive("half_fov_rad", self.half_fov_rad)
        require_positive("roll_limit_rad", self.roll_limit_rad)
        require_positive("min_range_m", self.min_range_m)
        if self.half_fov_rad >= math.pi / 2:
            raise ValueError(f"half_fov_rad must be < pi/2, got {self.half_fov_rad!r}")
        if self.edge_bearing_rad >= self.half_fov_rad:
            raise ValueError(
                "edge_bearing_rad (eta_d) must lie inside the view, |eta_d| < half_fov_rad "
                f"(seed 3.2): got eta_d={self.edge_bearing_rad!r}, "
                f"half_fov={self.half_fov_rad!r}"
            )
        if self.roll_limit_rad >= math.pi / 2:
            raise ValueError(f"roll_limit_rad must be < pi/2, got {self.roll_limit_rad!r}")


def single_obstacle_roll(
    edge: EdgeEstimate, airspeed_mps: float, side: PassSide, gains: SingleObstacleGains
) -> float:
    """Roll command (rad) of seed eq 3.10/3.11, saturated at gains.roll_limit_rad.

    phi = atan(V^2/(g rho_hat) sin(eta_hat) + V k/g (eta_hat - eta_d)), eta_d = side.sign *
    gains.edge_bearing_rad. rho_hat is floored at gains.min_range_m, so rho_hat -> 0 gives a
    saturated, never a NaN, roll.
    """
    require_positive("airspeed_mps", airspeed_mps)
    return single_obstacle_roll_in_wind(edge, airspeed_mps, 0.0, side, gains)


def single_obstacle_roll_in_wind(
    edge: EdgeEstimate,
    ground_speed_mps: float,
    crab_rad: float,
    side: PassSide,
    gains: SingleObstacleGains,
) -> float:
    """Roll command (rad) of seed eq 3.11 flown along the ground velocity, in a steady wind.

    edge.bearing_rad is the held edge's bearing from the ground course chi (not the nose),
    crab_rad = psi - chi (heading minus course). A static obstacle moves relative to the
    aircraft at minus the ground velocity, so eq 3.8 holds with Vg for V and the course for
    the heading: eta_hat_dot = Vg/rho_hat sin(eta_hat) - chi_dot. The ground velocity
    Va u(psi) + w turns at chi_dot = g tan(phi) cos(psi - chi) / Vg when the heading turns at
    psi_dot = g/Va tan(phi). Choosing chi_dot = Vg/rho_hat sin(eta_hat) + k (eta_hat - eta_d)
    gives eta_hat_dot = -k (eta_hat - eta_d) as in 3.10, and

        phi = atan((Vg^2/(g rho_hat) sin(eta_hat) + Vg k/g (eta_hat - eta_d)) / cos(crab)).

    Theorem 3.2.1 is geometric (the track meets the tangent at eta_d), so the ground track
    converges on the same orbit, R / cos(eta_d) about the centre, whatever the wind. With no
    wind (crab 0, Vg = Va) this is 3.11. Saturated at gains.roll_limit_rad; rho_hat floored
    at gains.min_range_m; |crab| is capped at 60 deg (cos > 0.5).
    """
    require_positive("ground_speed_mps", ground_speed_mps)
    require_finite("crab_rad", crab_rad)
    eta_d = side.sign * gains.edge_bearing_rad
    rho_hat = max(edge.range_m, gains.min_range_m)
    eta_hat = edge.bearing_rad
    turn = (ground_speed_mps**2 / (GRAVITY_MPS2 * rho_hat)) * math.sin(eta_hat) + (
        ground_speed_mps * gains.k_per_s / GRAVITY_MPS2
    ) * (eta_hat - eta_d)
    roll = math.atan(turn / max(math.cos(crab_rad), 0.5))
    return min(max(roll, -gains.roll_limit_rad), gains.roll_limit_rad)


def edge_rates(
    edge: EdgeEstimate, radius_m: float, airspeed_mps: float, roll_rad: float
) -> tuple[float, float]:
    """(rho_hat_dot, eta_hat_dot) of seed eq 3.9 and 3.8 for a cylinder of radius_m."""
    require_positive("airspeed_mps", airspeed_mps)
    require_positive("edge range_m", edge.range_m)
    rho_hat, eta_hat = edge.range_m, edge.bearing_rad
    rho_dot = -airspeed_mps * (math.cos(eta_hat) - radius_m / rho_hat * math.sin(eta_hat))
    eta_dot = airspeed_mps / rho_hat * math.sin(eta_hat) - GRAVITY_MPS2 / airspeed_mps * math.tan(
        roll_rad
    )
    return rho_dot, eta_dot


def limit_cycle_radius_m(radius_m: float, edge_bearing_rad: float) -> float:
    """Orbit radius of Theorem 3.2.1: R sqrt(1 + tan^2 eta_d) (= R / cos eta_d)."""
    require_positive("radius_m", radius_m)
    return radius_m * math.sqrt(1.0 + math.tan(edge_bearing_rad) ** 2)


# ---------------------------------------------------------------------------------------
# Take-command / hand-back supervisor


class AvoidanceMode(Enum):
    """Who flies the aircraft: the mission (waypoint tracker) or the reactive law."""

    MISSION = "mission"
    AVOIDING = "avoiding"
    COASTING = "coasting"
    FILLS_VIEW = "fills_view"


@dataclass(frozen=True)
class ObstacleSighting:
    """One segmented obstacle in the current frame, bearings already de-rolled.

    range_m is the range to its edges (tangent length). A *_clipped flag says that edge
    lies at or beyond the image border, so its bearing is the border's, not the edge's.
    """

    range_m: float
    left_edge_bearing_rad: float
    right_edge_bearing_rad: float
    left_clipped: bool = False
    right_clipped: bool = False

    def __post_init__(self) -> None:
        require_positive("range_m", self.range_m)
        require_finite("left_edge_bearing_rad", self.left_edge_bearing_rad)
        require_finite("right_edge_bearing_rad", self.right_edge_bearing_rad)
        if not -math.pi / 2 < self.left_edge_bearing_rad <= self.right_edge_bearing_rad:
            raise ValueError(
                "need -pi/2 < left_edge_bearing_rad <= right_edge_bearing_rad, got "
                f"{self.left_edge_bearing_rad!r}, {self.right_edge_bearing_rad!r}"
            )
        if self.right_edge_bearing_rad >= math.pi / 2:
            raise ValueError(
                f"right_edge_bearing_rad must be < pi/2, got {self.right_edge_bearing_rad!r}"
            )


@dataclass(frozen=True)
class SupervisorInput:
    """What the supervisor sees each step: own state, the mission's course, the sighting.

    pass_side: the side to take command on, when the caller already knows it (an obstacle
    taken on again soon after a hand-back keeps the side it was being passed on: choosing
    afresh from a course that points at it can pick the other side and cut across its
    front); None lets the supervisor choose (`_choose_side`).

    ground_course_rad, ground_speed_mps: the ground velocity (GPS). Given, the law is flown
    along it (`single_obstacle_roll_in_wind`); None: along the nose at the airspeed (3.11).
    """

    time_s: float
    north_m: float
    east_m: float
    yaw_rad: float
    airspeed_mps: float
    mission_course_rad: float
    sighting: ObstacleSighting | None = None
    pass_side: PassSide | None = None
    ground_course_rad: float | None = None
    ground_speed_mps: float | None = None

    def __post_init__(self) -> None:
        for name in ("time_s", "north_m", "east_m", "yaw_rad", "mission_course_rad"):
            require_finite(name, getattr(self, name))
        require_positive("airspeed_mps", self.airspeed_mps)
        if (self.ground_course_rad is None) != (self.ground_speed_mps is None):
            raise ValueError("give ground_course_rad and ground_speed_mps together, or neither")
        if self.ground_course_rad is not None and self.ground_speed_mps is not None:
            require_finite("ground_course_rad", self.ground_course_rad)
            require_positive("ground_speed_mps", self.ground_speed_mps)

    @property
    def crab_rad(self) -> float:
        """Heading minus ground course (wrapped); 0 without a ground velocity."""
        if self.ground_course_rad is None:
            return 0.0
        return wrap_pi(self.yaw_rad - self.ground_course_rad)


@dataclass(frozen=True)
class SupervisorConfig:
    """Take-command and hand-back thresholds (seed 3.5.1: override within ~70 m in view).

    clearance_m: the mission path is blocked when it passes within R + clearance_m of the
    obstacle centre. safety_margin_m: the law holds the tangent of the cylinder inflated
    by this much, so the orbit of Theorem 3.2.1 becomes (R + margin)/cos(eta_d) instead of
    R/cos(eta_d), which clears the surface by only R (1/cos(eta_d) - 1), a few per cent
    of R for an eta_d inside a narrow view. release_margin_m: extra clearance demanded
    before handing back, so
    the hand-back cannot re-trigger a take-command on the next step. coast_timeout_s: how
    long a lost (flickering) obstacle is flown on its remembered position before the
    command is handed back as stale. default_radius_m: radius assumed while no sighting
    has shown both edges. climb_pitch_rad: pitch commanded when the obstacle fills the view.
    """

    gains: SingleObstacleGains = SingleObstacleGains()
    engage_range_m: float = 70.0
    clearance_m: float = 10.0
    safety_margin_m: float = 5.0
    release_margin_m: float = 5.0
    coast_timeout_s: float = 2.0
    default_radius_m: float = 10.0
    cruise_pitch_rad: float = 0.0
    climb_pitch_rad: float = math.radians(15.0)

    def __post_init__(self) -> None:
        for name in (
            "engage_range_m",
            "clearance_m",
            "coast_timeout_s",
            "default_radius_m",
            "climb_pitch_rad",
        ):
            require_positive(name, getattr(self, name))
        require_finite("release_margin_m", self.release_margin_m)
        require_finite("safety_margin_m", self.safety_margin_m)
        if self.safety_margin_m < 0.0:
            raise ValueError(f"safety_margin_m must be >= 0, got {self.safety_margin_m!r}")
        require_finite("cruise_pitch_rad", self.cruise_pitch_rad)
        if self.release_margin_m < 0.0:
            raise ValueError(f"release_margin_m must be >= 0, got {self.release_margin_m!r}")
        if self.climb_pitch_rad >= math.pi / 2 or abs(self.cruise_pitch_rad) >= math.pi / 2:
            raise ValueError("pitch settings must lie in (-pi/2, pi/2)")


@dataclass(frozen=True)
class SupervisorState:
    """Latched decision and the remembered obstacle (NE of its centre, its radius)."""

    mode: AvoidanceMode = AvoidanceMode.MISSION
    side: PassSide | None = None
    obstacle_north_m: float = 0.0
    obstacle_east_m: float = 0.0
    obstacle_radius_m: float = 0.0
    last_seen_s: float = -math.inf


@dataclass(frozen=True)
class SupervisorOutput:
    """setpoint is None while the mission flies; reason says why the mode is what it is."""

    mode: AvoidanceMode
    setpoint: AttitudeSetpoint | None
    reason: str


@dataclass(frozen=True)
class _Disc:
    north_m: float
    east_m: float
    radius_m: float


def _disc_from_sighting(
    inp: SupervisorInput, sighting: ObstacleSighting, fallback_radius_m: float
) -> _Disc:
    """Centre and radius of the cylinder whose tangent points the sighting shows.

    Both edges visible: half-angle a = (eta_r - eta_l)/2, R = rho_hat tan a, centre at
    rho_hat / cos a on the mid bearing. One edge clipped: the visible edge and the fallback
    radius place the centre R beyond the tangent point, perpendicular to its line of sight.
    """
    rho_hat = sighting.range_m
    if not sighting.left_clipped and not sighting.right_clipped:
        half = 0.5 * (sighting.right_edge_bearing_rad - sighting.left_edge_bearing_rad)
        radius = rho_hat * math.tan(half)
        centre_range = rho_hat / math.cos(half)
        bearing = 0.5 * (sighting.right_edge_bearing_rad + sighting.left_edge_bearing_rad)
    else:
        radius = fallback_radius_m
        centre_range = math.hypot(rho_hat, radius)
        offset = math.atan2(radius, rho_hat)
        if not sighting.left_clipped:
            bearing = sighting.left_edge_bearing_rad + offset
        else:
            bearing = sighting.right_edge_bearing_rad - offset
    course = inp.yaw_rad + bearing
    return _Disc(
        inp.north_m + centre_range * math.cos(course),
        inp.east_m + centre_range * math.sin(course),
        radius,
    )


def _ray_miss_distance_m(inp: SupervisorInput, disc: _Disc) -> float:
    """Closest approach to the disc centre of the ray along the mission course.

    A centre behind the aircraft (along <= 0) is never approached by the ray, which only
    moves away from it: the distance returned is then infinite (the obstacle is passed).
    """
    dn, de = disc.north_m - inp.north_m, disc.east_m - inp.east_m
    un, ue = math.cos(inp.mission_course_rad), math.sin(inp.mission_course_rad)
    along = dn * un + de * ue
    if along <= 0.0:
        return math.inf
    return abs(dn * ue - de * un)


def _model_edge(inp: SupervisorInput, disc: _Disc, side: PassSide) -> EdgeEstimate:
    """Tangent point of the remembered disc for `side`, seen from the aircraft now."""
    dn, de = disc.north_m - inp.north_m, disc.east_m - inp.east_m
    centre_range = math.hypot(dn, de)
    centre_bearing = wrap_pi(math.atan2(de, dn) - inp.yaw_rad)
    ratio = min(disc.radius_m / centre_range, 1.0) if centre_range > 0.0 else 1.0
    half = math.asin(ratio)
    bearing = wrap_pi(centre_bearing - side.sign * half)
    rho_hat = math.sqrt(max(centre_range**2 - disc.radius_m**2, 0.0))
    return EdgeEstimate(rho_hat, bearing)


def _choose_side(inp: SupervisorInput, disc: _Disc, gains: SingleObstacleGains) -> PassSide:
    """The side whose held-edge course is the smaller turn from the present course.

    Holding an edge at eta_d means flying the course along which the edge is seen eta_d
    off (the law is flown on the ground course when GPS gives it, else on the nose), so the
    turn a side asks for is its edge bearing from that course minus its eta_d. That turn is
    what must be flown before the post is reached; the mission course the path is judged
    along says nothing about it (a course predicted along a turn or to a leg points at the
    post by construction, which makes the two sides a coin toss: sweep run 039 chose the
    side 49 deg of turn away, against the wind's drift, and hit the post). The bearings are
    the nose's plus the crab angle yaw - ground course: both turns shift by it, and their
    sizes do not (single_obstacles seed-1 run 013: the nose 16 deg left of the track, on
    the post; from the nose the left was the smaller turn by 2 deg, from the track, which
    passed 20 m right of the post, it was 49 deg against 18, and the left pass crossed the
    post's front at 2.88 m)."""
    left = _model_edge(inp, disc, PassSide.LEFT)
    right = _model_edge(inp, disc, PassSide.RIGHT)
    eta_d = gains.edge_bearing_rad
    turn_left = wrap_pi(left.bearing_rad + inp.crab_rad - eta_d)
    turn_right = wrap_pi(right.bearing_rad + inp.crab_rad + eta_d)
    return PassSide.LEFT if abs(turn_left) <= abs(turn_right) else PassSide.RIGHT


class SingleObstacleSupervisor:
    """Pure state machine deciding when the single-obstacle law overrides the mission.

    MISSION -> AVOIDING when a sighting is within engage_range_m and the mission course
    passes within R + clearance_m of it; the pass side is chosen then and latched.
    AVOIDING: the law (3.11) flies the measured edge; if that edge is clipped or the
    sighting drops out, the remembered disc supplies the edge (COASTING) for up to
    coast_timeout_s, so a flickering detection keeps the turn away rather than steering
    back into the obstacle. Both edges clipped (the obstacle fills the view): FILLS_VIEW,
    maximum roll to the latched side and climb_pitch_rad. Hand-back to MISSION when the
    obstacle has left the view (no sighting, or its centre outside the half field of view)
    and the mission course clears it by R + clearance_m + release_margin_m, or when it has
    been lost for longer than coast_timeout_s.
    """

    def __init__(self, config: SupervisorConfig) -> None:
        self.config = config

    def step(
        self, state: SupervisorState, inp: SupervisorInput
    ) -> tuple[SupervisorState, SupervisorOutput]:
        """Advance one step: the new state and the command for this step."""
        cfg = self.config
        sighting = inp.sighting
        if sighting is not None:
            fallback = state.obstacle_radius_m if state.side is not None else 0.0
            disc = _disc_from_sighting(inp, sighting, fallback or cfg.default_radius_m)
            state = replace(
                state,
                obstacle_north_m=disc.north_m,
                obstacle_east_m=disc.east_m,
                obstacle_radius_m=disc.radius_m,
                last_seen_s=inp.time_s,
            )
        disc = _Disc(state.obstacle_north_m, state.obstacle_east_m, state.obstacle_radius_m)

        if state.mode is AvoidanceMode.MISSION:
            if sighting is None or sighting.range_m > cfg.engage_range_m:
                return state, SupervisorOutput(AvoidanceMode.MISSION, None, "no obstacle near")
            if _ray_miss_distance_m(inp, disc) > disc.radius_m + cfg.clearance_m:
                return state, SupervisorOutput(AvoidanceMode.MISSION, None, "path clear")
            side = inp.pass_side or _choose_side(inp, disc, cfg.gains)
            state = replace(state, mode=AvoidanceMode.AVOIDING, side=side)

        if state.side is None:
            raise RuntimeError("supervisor state is avoiding without a pass side")
        side = state.side
        lost_for_s = inp.time_s - state.last_seen_s
        centre_bearing = wrap_pi(
            math.atan2(disc.east_m - inp.east_m, disc.north_m - inp.north_m) - inp.yaw_rad
        )
        in_view = sighting is not None and abs(centre_bearing) < cfg.gains.half_fov_rad
        clear = (
            _ray_miss_distance_m(inp, disc) > disc.radius_m + cfg.clearance_m + cfg.release_margin_m
        )
        if (not in_view and clear) or lost_for_s > cfg.coast_timeout_s:
            reason = "passed the obstacle" if clear else "obstacle lost beyond coast timeout"
            return SupervisorState(), SupervisorOutput(AvoidanceMode.MISSION, None, reason)

        if sighting is not None and sighting.left_clipped and sighting.right_clipped:
            roll = side.sign * -cfg.gains.roll_limit_rad
            state = replace(state, mode=AvoidanceMode.FILLS_VIEW)
            setpoint = AttitudeSetpoint(roll, cfg.climb_pitch_rad, inp.time_s)
            return state, SupervisorOutput(
                AvoidanceMode.FILLS_VIEW, setpoint, "obstacle fills the view: turn away and climb"
            )

        held_clipped = sighting is not None and (
            sighting.left_clipped if side is PassSide.LEFT else sighting.right_clipped
        )
        inflated = replace(disc, radius_m=disc.radius_m + cfg.safety_margin_m)
        if sighting is not None and not held_clipped:
            mode, reason = AvoidanceMode.AVOIDING, "holding the inflated edge at eta_d"
        else:
            mode, reason = AvoidanceMode.COASTING, "edge not measured: flying the remembered disc"
        edge = _model_edge(inp, inflated, side)
        if inp.ground_course_rad is None or inp.ground_speed_mps is None:
            roll = single_obstacle_roll(edge, inp.airspeed_mps, side, cfg.gains)
        else:
            # The aircraft moves along its ground course, not its nose: held from the nose,
            # a crab toward the post (a crosswind pushing onto it) points the ground track
            # at the inflated edge (sweep run 077: crab 25 deg = eta_d, 0.59 m).
            from_course = EdgeEstimate(edge.range_m, wrap_pi(edge.bearing_rad + inp.crab_rad))
            roll = single_obstacle_roll_in_wind(from_course, inp.ground_speed_mps, inp.crab_rad,
                                                side, cfg.gains)
        state = replace(state, mode=mode)
        setpoint = AttitudeSetpoint(roll, cfg.cruise_pitch_rad, inp.time_s)
        return state, SupervisorOutput(mode, setpoint, reason)
