"""Outer loops of the SITL autopilot, by successive loop closure (seed A.4.1, ref. [40];
Beard & McLain ch. 6).

The aircraft models close the inner loops (roll -> aileron, pitch -> elevator, airspeed ->
throttle); this module closes the loops around them:

* course -> roll:  phi_c = phi_ff + kp (chi_c - chi) + ki int (chi_c - chi) dt, the error
  wrapped to (-pi, pi], clamped to +/- ROLL_LIMIT_DEG;
* altitude -> pitch: theta_c = kp (h_c - h) - kd h_dot + ki int (h_c - h) dt, clamped to
  [PTCH_LIM_MIN_DEG, PTCH_LIM_MAX_DEG];
* airspeed: the command clamped to [AIRSPEED_MIN, AIRSPEED_MAX], passed to the model.

Around them, in every mode (`sitl.modes.Navigator.step`): ArduPlane's stall prevention
(`stall_roll_limit_rad`, `underspeed_pitch_rad`, `energy_airspeed_mps`), the roll reference
model that gives the aircraft ArduPlane's step response (`RollReference`) and the bound that
keeps the flown bank within the limit (`roll_limit_protected_rad`).

Both integrators stop integrating while the output is saturated in the direction the error
pushes (conditional integration), so a long turn or climb does not wind them up. Bandwidth
separation: with the default gains the course loop's time constant V / (g kp) is ~0.5 s at
13 m/s and ~1 s at 25 m/s, two to four times the inner roll loop's ~0.25 s. With the line
field's k_path = 0.03 the cross-track loop is damped near 0.7 at 25 m/s (tau V K = 0.5).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sitl.parameters import ParameterTable
from vision.frames import wrap_pi


@dataclass(frozen=True)
class OuterLoopGains:
    """Gains and limits of the outer loops (angles in rad, altitudes in m, speeds in m/s)."""

    course_kp: float
    course_ki: float
    altitude_kp: float
    altitude_ki: float
    altitude_kd: float
    roll_limit_rad: float
    pitch_min_rad: float
    pitch_max_rad: float
    airspeed_min_mps: float
    airspeed_max_mps: float

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if not math.isfinite(value):
                raise ValueError(f"OuterLoopGains.{name} must be finite, got {value}")
        if min(self.course_kp, self.course_ki, self.altitude_kp, self.altitude_ki,
               self.altitude_kd) < 0.0:
            raise ValueError("OuterLoopGains: gains must be >= 0")
        if not 0.0 < self.roll_limit_rad < math.pi / 2:
            raise ValueError(f"roll_limit_rad must lie in (0, pi/2), got {self.roll_limit_rad}")
        if not self.pitch_min_rad <= 0.0 <= self.pitch_max_rad:
            raise ValueError("need pitch_min_rad <= 0 <= pitch_max_rad")
        if not 0.0 < self.airspeed_min_mps <= self.airspeed_max_mps:
            raise ValueError("need 0 < airspeed_min_mps <= airspeed_max_mps")

    @staticmethod
    def from_parameters(params: ParameterTable) -> OuterLoopGains:
        """The gains and limits the parameter table currently holds."""
        return OuterLoopGains(
            course_kp=params["CRS_KP"],
            course_ki=params["CRS_KI"],
            altitude_kp=params["ALT_KP"],
            altitude_ki=params["ALT_KI"],
            altitude_kd=params["ALT_KD"],
            roll_limit_rad=params.roll_limit_rad,
            pitch_min_rad=params.pitch_min_rad,
            pitch_max_rad=params.pitch_max_rad,
            airspeed_min_mps=params["AIRSPEED_MIN"],
            airspeed_max_mps=params["AIRSPEED_MAX"],
        )


@dataclass(frozen=True)
class OuterLoopInput:
    """What the outer loops read of one aircraft."""

    course_rad: float
    altitude_m: float
    climb_rate_mps: float
    airspeed_mps: float | None = None  # None: no airspeed sensor, no stall prevention
    roll_rad: float = 0.0

    def __post_init__(self) -> None:
        values = [self.course_rad, self.altitude_m, self.climb_rate_mps, self.roll_rad]
        if self.airspeed_mps is not None:
            values.append(self.airspeed_mps)
        if not all(math.isfinite(v) for v in values):
            raise ValueError(f"OuterLoopInput must be finite, got {self}")


@dataclass(frozen=True)
class AttitudeCommand:
    """Stabilised command for one aircraft; rudder_fraction None leaves the rudder to the
    model's yaw damper (see `sitl.aircraft.StabilisedCommand`)."""

    roll_rad: float
    pitch_rad: float
    airspeed_mps: float
    rudder_fraction: float | None = None


RUDDER_FULL_SCALE_RAD = math.radians(45.0)
"""ArduPlane's full rudder demand: forced_rpy_cd.z = 4500 cd is a servo at full throw."""


def rudder_fraction_from_yaw(yaw_rad: float) -> float:
    """ArduPlane's direct rudder demand of a GUIDED attitude target whose mask uses q's yaw:
    the yaw angle in centidegrees is the rudder output (+-4500 = full throw), so the
    fraction is yaw / 45 deg, limited to [-1, 1]."""
    return clamp(yaw_rad / RUDDER_FULL_SCALE_RAD, -1.0, 1.0)


def clamp(value: float, low: float, high: float) -> float:
    """value limited to [low, high]."""
    return low if value < low else high if value > high else value


STALL_PREVENTION_MIN_ROLL_RAD = math.radians(25.0)
"""ArduPlane's floor under the stall-prevention bank limit (load factor 1.10), which keeps
the aircraft manoeuvrable on a bad airspeed estimate."""

UNDERSPEED_PITCH_GAIN_RAD_PER_MPS = math.radians(3.0)
"""Nose-down pitch per m/s below AIRSPEED_MIN: the TECS-like speed priority of an underspeed."""


def stall_roll_limit_rad(roll_limit_rad: float, airspeed_mps: float,
                         airspeed_min_mps: float) -> float:
    """The bank limit of stall prevention (ArduPlane's `update_load_factor`).

    A level turn at bank phi has load factor n = 1 / cos(phi) and needs C_L = n W / (q S);
    keeping n <= (Va / V_min)^2 keeps C_L at or below its value in level flight at V_min,
    so the limit is phi_max = acos((V_min / Va)^2). Below V_min, and never less than that,
    the limit is 25 deg, as in ArduPlane. The result never exceeds `roll_limit_rad`.
    """
    ratio = airspeed_mps / airspeed_min_mps
    if ratio <= 1.0:
        return min(roll_limit_rad, STALL_PREVENTION_MIN_ROLL_RAD)
    limit = math.acos(1.0 / (ratio * ratio))
    return min(roll_limit_rad, max(limit, STALL_PREVENTION_MIN_ROLL_RAD))


ROLL_REFERENCE_WN_RADPS = 6.2
"""Natural frequency of the roll reference model (`RollReference`)."""

ROLL_REFERENCE_ZETA = 0.42
"""Damping of the roll reference model: with the 6-DOF's inner loop behind it, a +-20 deg
GUIDED step at 25 m/s rises (10-90 %) in 0.28 s and overshoots 19-21 %, ArduPlane's figures
(bench/roll_steps.py)."""


class RollReference:
    """A second-order reference model the roll command passes through before the inner loop:
    phi_r'' = wn^2 (phi_c - phi_r) - 2 zeta wn phi_r', integrated semi-implicitly.

    The 6-DOF's inner roll loop alone rises in ~0.18 s with a few % of overshoot; ArduPlane's
    measured GUIDED step rises in 0.28 s with ~20 %. Shaping the command with an underdamped
    model and letting the (faster) inner loop follow it gives the aircraft ArduPlane's step."""

    def __init__(self, wn_radps: float = ROLL_REFERENCE_WN_RADPS,
                 zeta: float = ROLL_REFERENCE_ZETA) -> None:
        if not (math.isfinite(wn_radps) and wn_radps > 0.0 and math.isfinite(zeta)
                and zeta > 0.0):
            raise ValueError(f"RollReference needs wn > 0 and zeta > 0, got {wn_radps}, {zeta}")
        self.wn_radps = wn_radps
        self.zeta = zeta
        self.roll_rad: float | None = None
        self.rate_radps = 0.0

    def reset(self, roll_rad: float) -> None:
        self.roll_rad = roll_rad
        self.rate_radps = 0.0

    def update(self, roll_cmd_rad: float, dt_s: float) -> float:
        """The reference roll after dt_s of following `roll_cmd_rad` (substeps <= 5 ms)."""
        if self.roll_rad is None:
            self.reset(roll_cmd_rad)
        assert self.roll_rad is not None
        steps = max(1, math.ceil(dt_s / 0.005 - 1e-9))
        h = dt_s / steps
        wn, zeta = self.wn_radps, self.zeta
        for _ in range(steps):
            accel = wn * wn * (roll_cmd_rad - self.roll_rad) - 2.0 * zeta * wn * self.rate_radps
            self.rate_radps += h * accel
            self.roll_rad += h * self.rate_radps
        return self.roll_rad


ROLL_OVERSHOOT_ALLOWANCE = 0.5
"""The fraction of a roll step the inner loops may overshoot; the protection below keeps the
peak of a step of that overshoot at the limit."""


ROLL_LIMIT_MARGIN = 0.06
"""Fraction of the bank limit kept free of commands: the 6-DOF's roll wanders about a
command held in a tight, fast turn (roll-yaw coupling) by up to ~2 deg."""

ROLL_LIMIT_EXCESS_GAIN = 1.0
"""Radians of command taken off per radian of bank beyond the limit."""


def roll_limit_protected_rad(roll_cmd_rad: float, limit_rad: float, roll_rad: float) -> float:
    """The roll command, lowered so that its step overshoot cannot carry the bank past the limit.

    With L the limit less ROLL_LIMIT_MARGIN of it: a step from phi to phi_c that overshoots
    by the fraction s (ROLL_OVERSHOOT_ALLOWANCE) peaks at phi + (1 + s)(phi_c - phi); holding
    that at +-L bounds phi_c to phi + (+-L - phi) / (1 + s). At phi = L the bound is L itself,
    so a steady turn at the limit keeps its bank; past L the bound is L - k (phi - L) (k =
    ROLL_LIMIT_EXCESS_GAIN), which pulls the bank back. It depends on phi alone, as extra
    negative feedback, so it cannot destabilise a roll loop that is stable on its own."""
    s, k = ROLL_OVERSHOOT_ALLOWANCE, ROLL_LIMIT_EXCESS_GAIN
    limit_rad *= 1.0 - ROLL_LIMIT_MARGIN
    ceiling = min(roll_rad + (limit_rad - roll_rad) / (1.0 + s),
                  limit_rad - k * max(0.0, roll_rad - limit_rad))
    floor = max(roll_rad + (-limit_rad - roll_rad) / (1.0 + s),
                -limit_rad - k * min(0.0, roll_rad + limit_rad))
    return clamp(roll_cmd_rad, floor, ceiling)


def underspeed_pitch_rad(pitch_rad: float, airspeed_mps: float, airspeed_min_mps: float,
                         pitch_min_rad: float) -> float:
    """`pitch_rad` lowered by UNDERSPEED_PITCH_GAIN per m/s below V_min (TECS's underspeed
    priority: with the throttle already at its limit, only the nose can buy back speed)."""
    deficit = airspeed_min_mps - airspeed_mps
    if deficit <= 0.0:
        return pitch_rad
    return max(pitch_min_rad, pitch_rad - UNDERSPEED_PITCH_GAIN_RAD_PER_MPS * deficit)


def energy_airspeed_mps(cruise_mps: float, reference_altitude_m: float, altitude_m: float,
                        gravity_mps2: float = 9.80665) -> float:
    """The airspeed that holds the total energy of cruise at the reference altitude:
    V^2 / 2 + g h = V_c^2 / 2 + g h_ref, so V = sqrt(V_c^2 + 2 g (h_ref - h)) (0 when the
    aircraft is so high that no speed is left). The airspeed loop then drives the throttle
    from the energy error, as TECS does when GUIDED ignores the thrust."""
    squared = cruise_mps * cruise_mps + 2.0 * gravity_mps2 * (reference_altitude_m - altitude_m)
    return math.sqrt(max(squared, 0.0))


class OuterLoops:
    """The course, altitude and airspeed loops with their integrator states."""

    def __init__(self) -> None:
        self.course_integral_rad_s = 0.0
        self.altitude_integral_m_s = 0.0

    def reset(self, gains: OuterLoopGains, trim_pitch_rad: float = 0.0) -> None:
        """Restart the integrators so that, at zero error, the altitude loop commands
        `trim_pitch_rad` (bumpless hand-over: from the trimmed start, or back from GUIDED).

        The models' pitch loops have no integrator of their own, so without this the
        aircraft would sag until the altitude integrator found the trim pitch.
        """
        self.course_integral_rad_s = 0.0
        pitch = clamp(trim_pitch_rad, gains.pitch_min_rad, gains.pitch_max_rad)
        self.altitude_integral_m_s = pitch / gains.altitude_ki if gains.altitude_ki > 0.0 else 0.0

    def roll(self, gains: OuterLoopGains, course_cmd_rad: float, course_rad: float,
             roll_ff_rad: float, dt_s: float) -> float:
        """Course -> roll: PI on the wrapped course error plus the feed-forward, clamped."""
        error = float(wrap_pi(course_cmd_rad - course_rad))
        unclamped = (roll_ff_rad + gains.course_kp * error
                     + gains.course_ki * self.course_integral_rad_s)
        limit = gains.roll_limit_rad
        saturated = (unclamped >= limit and error > 0.0) or (unclamped <= -limit and error < 0.0)
        if not saturated and gains.course_ki > 0.0:
            self.course_integral_rad_s += error * dt_s
            # The integrator alone never needs more than the whole roll range.
            bound = limit / gains.course_ki
            self.course_integral_rad_s = clamp(self.course_integral_rad_s, -bound, bound)
        return clamp(roll_ff_rad + gains.course_kp * error
                     + gains.course_ki * self.course_integral_rad_s, -limit, limit)

    def pitch(self, gains: OuterLoopGains, altitude_cmd_m: float, altitude_m: float,
              climb_rate_mps: float, dt_s: float) -> float:
        """Altitude -> pitch: PID (derivative on the measured climb rate), clamped."""
        error = altitude_cmd_m - altitude_m
        unclamped = (gains.altitude_kp * error - gains.altitude_kd * climb_rate_mps
                     + gains.altitude_ki * self.altitude_integral_m_s)
        saturated = ((unclamped >= gains.pitch_max_rad and error > 0.0)
                     or (unclamped <= gains.pitch_min_rad and error < 0.0))
        if not saturated and gains.altitude_ki > 0.0:
            self.altitude_integral_m_s += error * dt_s
            bound = max(gains.pitch_max_rad, -gains.pitch_min_rad) / gains.altitude_ki
            self.altitude_integral_m_s = clamp(self.altitude_integral_m_s, -bound, bound)
        return clamp(gains.altitude_kp * error - gains.altitude_kd * climb_rate_mps
                     + gains.altitude_ki * self.altitude_integral_m_s,
                     gains.pitch_min_rad, gains.pitch_max_rad)

    def command(self, gains: OuterLoopGains, sample: OuterLoopInput, course_cmd_rad: float,
                altitude_cmd_m: float, airspeed_cmd_mps: float, roll_ff_rad: float,
                dt_s: float) -> AttitudeCommand:
        """All three loops for one control period."""
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            raise ValueError(f"dt_s must be positive and finite, got {dt_s}")
        for name, value in (("course_cmd_rad", course_cmd_rad), ("altitude_cmd_m", altitude_cmd_m),
                            ("airspeed_cmd_mps", airspeed_cmd_mps), ("roll_ff_rad", roll_ff_rad)):
            if not math.isfinite(value):
                raise ValueError(f"{name} must be finite, got {value}")
        return AttitudeCommand(
            roll_rad=self.roll(gains, course_cmd_rad, sample.course_rad, roll_ff_rad, dt_s),
            pitch_rad=self.pitch(gains, altitude_cmd_m, sample.altitude_m,
                                 sample.climb_rate_mps, dt_s),
            airspeed_mps=clamp(airspeed_cmd_mps, gains.airspeed_min_mps, gains.airspeed_max_mps),
        )

    @staticmethod
    def clamp_attitude(gains: OuterLoopGains, roll_rad: float, pitch_rad: float
                       ) -> tuple[float, float]:
        """GUIDED setpoints limited to the roll and pitch limits."""
        return (clamp(roll_rad, -gains.roll_limit_rad, gains.roll_limit_rad),
                clamp(pitch_rad, gains.pitch_min_rad, gains.pitch_max_rad))
