"""The SITL autopilot's typed parameter table, named after ArduPlane's parameters.

Every parameter has a unit, a range and a real effect on the aircraft (the docstring of
`PARAMETER_SPECS` entries says where). `ParameterTable.set` refuses NaN, infinities, values
outside the range and values that break a relation between parameters (cruise airspeed inside
the airspeed limits), with a reason. The MAVLink layer maps PARAM_SET onto `set` and reports
the reason in a STATUSTEXT when refused.

Names follow ArduPlane where ArduPlane has the parameter. The loop gains and the vector-field
gains have project names (``CRS_*``, ``ALT_*``, ``VF_*``): ArduPlane's L1/TECS controllers are a
different design, so reusing their names would mislead. The GUIDED attitude-setpoint timeout is
no parameter: ArduPlane fixes it at 3 s in its code (`sitl.modes.GUIDED_TIMEOUT_S`).
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass


@dataclass(frozen=True)
class ParameterSpec:
    """One parameter: name, default, inclusive range, unit and what it does."""

    name: str
    default: float
    minimum: float
    maximum: float
    unit: str
    description: str

    def __post_init__(self) -> None:
        if not (self.minimum <= self.default <= self.maximum):
            raise ValueError(f"{self.name}: default {self.default} outside its range")


PARAMETER_SPECS: tuple[ParameterSpec, ...] = (
    ParameterSpec("ROLL_LIMIT_DEG", 45.0, 5.0, 80.0, "deg",
                  "Bank limit of the course loop and clamp of GUIDED roll setpoints."),
    ParameterSpec("PTCH_LIM_MAX_DEG", 20.0, 0.0, 45.0, "deg",
                  "Nose-up limit of the altitude loop and clamp of GUIDED pitch setpoints."),
    ParameterSpec("PTCH_LIM_MIN_DEG", -25.0, -45.0, 0.0, "deg",
                  "Nose-down limit of the altitude loop and clamp of GUIDED pitch setpoints."),
    ParameterSpec("AIRSPEED_CRUISE", 13.0, 5.0, 40.0, "m/s",
                  "Airspeed commanded in every mode unless DO_CHANGE_SPEED or thrust overrides."),
    ParameterSpec("AIRSPEED_MIN", 9.0, 5.0, 40.0, "m/s",
                  "Lowest airspeed ever commanded; GUIDED thrust 0 maps to it. Stall "
                  "prevention keeps the load factor within (Va / AIRSPEED_MIN)^2. The 6-DOF "
                  "model's default is 1.2 x its stall speed rounded up (sitl.stall)."),
    ParameterSpec("AIRSPEED_MAX", 30.0, 5.0, 40.0, "m/s",
                  "Highest airspeed ever commanded; GUIDED thrust 1 maps to it."),
    ParameterSpec("WP_RADIUS", 90.0, 1.0, 500.0, "m",
                  "Bounds the turn distance at which a waypoint counts as reached and the "
                  "turn onto the next leg starts (ArduPlane default 90 m)."),
    ParameterSpec("WP_LOITER_RAD", 80.0, -1000.0, 1000.0, "m",
                  "Loiter radius of LOITER, RTL, GUIDED and loiter items; negative = "
                  "counter-clockwise (ArduPlane convention)."),
    ParameterSpec("RTL_ALTITUDE", -1.0, -1.0, 5000.0, "m",
                  "RTL altitude above home; -1 keeps the altitude at which RTL was entered "
                  "(ArduPlane 4.5+'s name; it was ALT_HOLD_RTL, in cm)."),
    ParameterSpec("TKOFF_ALT", 50.0, 0.0, 32767.0, "m",
                  "TAKEOFF mode and NAV_TAKEOFF without an altitude climb to this height "
                  "above home, then loiter."),
    ParameterSpec("LAND_FLARE_ALT", 3.0, 0.0, 30.0, "m",
                  "NAV_LAND: flare at this height above the landing point (ArduPlane's)."),
    ParameterSpec("LAND_FLARE_SEC", 2.0, 0.0, 10.0, "s",
                  "NAV_LAND: flare this many seconds of the measured sink rate above the "
                  "landing point, past half the final leg; 0 = by LAND_FLARE_ALT only."),
    ParameterSpec("LAND_PITCH_DEG", 0.0, -20.0, 20.0, "deg",
                  "NAV_LAND: lowest pitch in the flare (ArduPlane 4.5+'s name; it was "
                  "LAND_PITCH_CD)."),
    ParameterSpec("LAND_DISARMDELAY", 20.0, 0.0, 127.0, "s",
                  "NAV_LAND: disarm this long after the aircraft stopped flying (on the "
                  "runway); 0 = never."),
    ParameterSpec("TECS_LAND_ARSPD", -1.0, -1.0, 127.0, "m/s",
                  "NAV_LAND: airspeed on the approach; -1 = AIRSPEED_CRUISE. Commands stay "
                  "within AIRSPEED_MIN..MAX."),
    ParameterSpec("TECS_LAND_SINK", 0.25, 0.0, 2.0, "m/s",
                  "NAV_LAND: sink rate the flare brings the aircraft down to at touchdown."),
    ParameterSpec("LEVEL_ROLL_LIMIT", 5.0, 0.0, 45.0, "deg",
                  "NAV_LAND: bank limit in the flare (the wings held near level)."),
    ParameterSpec("CRS_KP", 2.5, 0.0, 10.0, "rad/rad",
                  "Course loop: roll command per radian of course error."),
    ParameterSpec("CRS_KI", 0.02, 0.0, 5.0, "1/s",
                  "Course loop integral gain (removes the steady error of an orbit in wind)."),
    ParameterSpec("ALT_KP", 0.04, 0.0, 1.0, "rad/m",
                  "Altitude loop: pitch command per metre of altitude error."),
    ParameterSpec("ALT_KI", 0.004, 0.0, 1.0, "rad/(m s)",
                  "Altitude loop integral gain (finds the trim pitch)."),
    ParameterSpec("ALT_KD", 0.02, 0.0, 1.0, "rad/(m/s)",
                  "Altitude loop damping: pitch command per m/s of climb rate."),
    ParameterSpec("VF_CHI_INF_DEG", 60.0, 1.0, 90.0, "deg",
                  "Straight-line vector field: course offset far from the line (chi_inf)."),
    ParameterSpec("VF_K_LINE", 0.03, 0.0001, 1.0, "1/m",
                  "Straight-line vector field: transition gain k_path."),
    ParameterSpec("VF_K_ORBIT", 2.0, 0.01, 20.0, "1",
                  "Orbit vector field: transition gain k_orbit (nondimensional)."),
)

_SPECS_BY_NAME: dict[str, ParameterSpec] = {spec.name: spec for spec in PARAMETER_SPECS}


class ParameterTable(Mapping[str, float]):
    """The live values of `PARAMETER_SPECS`; a read-only mapping with a validating `set`."""

    def __init__(self, overrides: Mapping[str, float] | None = None, *,
                 stall_speed_mps: float | None = None,
                 airspeed_min_default_mps: float | None = None) -> None:
        """`stall_speed_mps` is the airframe's 1 g stall speed (`sitl.stall`), None for a model
        that cannot stall: with it, AIRSPEED_MIN below it and a cruise below AIRSPEED_MIN are
        refused naming it, and AIRSPEED_MIN defaults to `airspeed_min_default_mps`."""
        self._values: dict[str, float] = {spec.name: spec.default for spec in PARAMETER_SPECS}
        self.version = 0
        """Counts the accepted updates: what is derived from the table is rebuilt when it moves."""
        if stall_speed_mps is not None and not (math.isfinite(stall_speed_mps)
                                                and stall_speed_mps > 0.0):
            raise ValueError(f"stall_speed_mps must be positive and finite, got {stall_speed_mps}")
        self.stall_speed_mps = stall_speed_mps
        if airspeed_min_default_mps is not None:
            self._values["AIRSPEED_MIN"] = float(airspeed_min_default_mps)
            # The default cruise rides on the minimum when the minimum is above it.
            self._values["AIRSPEED_CRUISE"] = max(self._values["AIRSPEED_CRUISE"],
                                                  self._values["AIRSPEED_MIN"])
        self.update(overrides or {})

    @staticmethod
    def spec(name: str) -> ParameterSpec:
        """The spec of `name`; ValueError naming the parameter when unknown."""
        try:
            return _SPECS_BY_NAME[name]
        except KeyError:
            raise ValueError(f"unknown parameter {name!r}") from None

    def __getitem__(self, name: str) -> float:
        return self._values[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._values)

    def __len__(self) -> int:
        return len(self._values)

    @staticmethod
    def check_value(name: str, value: float) -> str | None:
        """Why `value` is refused for `name` on its own (type, finiteness, range), or None."""
        if name not in _SPECS_BY_NAME:
            return f"unknown parameter {name!r}"
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return f"{name}: expected a number, got {value!r}"
        value = float(value)
        if not math.isfinite(value):
            return f"{name}: {value} is not a finite number"
        spec = _SPECS_BY_NAME[name]
        if not (spec.minimum <= value <= spec.maximum):
            return (f"{name}: {value:g} {spec.unit} outside "
                    f"[{spec.minimum:g}, {spec.maximum:g}]")
        return None

    def _check_relations(self, trial: Mapping[str, float], changed: str) -> str | None:
        stall = self.stall_speed_mps
        if stall is not None and trial["AIRSPEED_MIN"] < stall:
            return (f"{changed}: AIRSPEED_MIN {trial['AIRSPEED_MIN']:g} m/s is below the "
                    f"airframe's stall speed {stall:.1f} m/s")
        if stall is not None and trial["AIRSPEED_CRUISE"] < trial["AIRSPEED_MIN"]:
            return (f"{changed}: cruise airspeed {trial['AIRSPEED_CRUISE']:g} m/s is below "
                    f"AIRSPEED_MIN {trial['AIRSPEED_MIN']:g} m/s (the airframe stalls at "
                    f"{stall:.1f} m/s)")
        if not (trial["AIRSPEED_MIN"] <= trial["AIRSPEED_CRUISE"] <= trial["AIRSPEED_MAX"]):
            return (f"{changed}: needs AIRSPEED_MIN <= AIRSPEED_CRUISE <= AIRSPEED_MAX, got "
                    f"{trial['AIRSPEED_MIN']:g} / {trial['AIRSPEED_CRUISE']:g} / "
                    f"{trial['AIRSPEED_MAX']:g}")
        if abs(trial["WP_LOITER_RAD"]) < 1.0:
            return f"{changed}: |WP_LOITER_RAD| must be at least 1 m"
        if trial["RTL_ALTITUDE"] < 0.0 and trial["RTL_ALTITUDE"] != -1.0:
            return f"{changed}: RTL_ALTITUDE is -1 (keep altitude) or a height >= 0 m"
        return None

    def check(self, name: str, value: float) -> str | None:
        """The reason `set(name, value)` would be refused, or None when it would be accepted."""
        return self.check_many({name: value})

    def check_many(self, values: Mapping[str, float]) -> str | None:
        """The reason `update(values)` would be refused, or None."""
        for name, value in values.items():
            reason = self.check_value(name, value)
            if reason is not None:
                return reason
        trial = dict(self._values)
        trial.update({name: float(value) for name, value in values.items()})
        return self._check_relations(trial, ", ".join(values) or "parameters")

    def set(self, name: str, value: float) -> None:
        """Set a parameter; ValueError with the reason when refused (the table is unchanged)."""
        self.update({name: value})

    def update(self, values: Mapping[str, float]) -> None:
        """Set several parameters at once, checking relations on the result; all or nothing."""
        reason = self.check_many(values)
        if reason is not None:
            raise ValueError(reason)
        self._values.update({name: float(value) for name, value in values.items()})
        self.version += 1

    def as_dict(self) -> dict[str, float]:
        """A copy of all current values."""
        return dict(self._values)

    # Derived values in the units the control code uses.
    @property
    def roll_limit_rad(self) -> float:
        return math.radians(self._values["ROLL_LIMIT_DEG"])

    @property
    def pitch_max_rad(self) -> float:
        return math.radians(self._values["PTCH_LIM_MAX_DEG"])

    @property
    def pitch_min_rad(self) -> float:
        return math.radians(self._values["PTCH_LIM_MIN_DEG"])

    @property
    def loiter_radius_m(self) -> float:
        """Loiter radius magnitude."""
        return abs(self._values["WP_LOITER_RAD"])

    @property
    def loiter_direction(self) -> int:
        """+1 clockwise (seen from above), -1 counter-clockwise."""
        return 1 if self._values["WP_LOITER_RAD"] >= 0.0 else -1
