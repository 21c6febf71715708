"""The parameter list the SITL vehicle serves over MAVLink's parameter protocol.

Three kinds of parameter share one ordered list (the PARAM_VALUE param_index order):

1. the autopilot's `sitl.parameters.ParameterTable` (ROLL_LIMIT_DEG, PTCH_LIM_*, AIRSPEED_*,
   RTL_ALTITUDE, TKOFF_ALT, the loop gains ...), whose `set` refuses bad values with a reason;
2. ``MAV<n>_<GROUP>`` -- ArduPilot 4.7's stream rates (Hz, 0..50) of telemetry group GROUP on
   MAVLink instance n, n - 1 being the position of the ``--mavlink`` flag (4.7 renamed
   ``SR<n-1>_*`` to ``MAV<n>_*``, and serves only the new names);
3. ``ARMING_CHECK`` -- read by MAVProxy on connection; the SITL has no pre-arm checks to
   switch, so its value (ArduPilot's default, 1 = all) is stored and reported only.

Each value travels with ArduPlane's type for it (`PARAM_TYPES`: AIRSPEED_MIN INT16,
ARMING_CHECK INT32, ...; REAL32 otherwise), the value cast to float as ArduPilot does
(MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT, not bytewise). An integer parameter set to a fraction
keeps its integer part, as ArduPilot's `AP_Param::set_float` (which adds 0.01 first).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from pymavlink.dialects.v20 import ardupilotmega as mav

from sitl.parameters import ParameterTable

STREAM_GROUPS: tuple[str, ...] = (
    "RAW_SENS", "EXT_STAT", "RC_CHAN", "RAW_CTRL", "POSITION", "EXTRA1", "EXTRA2", "EXTRA3",
    "PARAMS", "ADSB",
)
"""ArduPilot's stream groups, in the order of MAV_DATA_STREAM ids 1..12 where they map."""

DEFAULT_STREAM_RATES_HZ: Mapping[str, float] = {
    "RAW_SENS": 1.0, "EXT_STAT": 1.0, "RC_CHAN": 1.0, "RAW_CTRL": 1.0, "POSITION": 1.0,
    "EXTRA1": 1.0, "EXTRA2": 1.0, "EXTRA3": 1.0, "PARAMS": 10.0, "ADSB": 0.0,
}
"""ArduPlane's defaults: every telemetry group at 1 Hz (a ground station raises them with
SET_MESSAGE_INTERVAL or REQUEST_DATA_STREAM, as the daemon does)."""

PARAM_TYPES: Mapping[str, int] = {
    "AIRSPEED_MIN": mav.MAV_PARAM_TYPE_INT16,
    "AIRSPEED_MAX": mav.MAV_PARAM_TYPE_INT16,
    "WP_RADIUS": mav.MAV_PARAM_TYPE_INT16,
    "WP_LOITER_RAD": mav.MAV_PARAM_TYPE_INT16,
    "TKOFF_ALT": mav.MAV_PARAM_TYPE_INT16,
    "LAND_DISARMDELAY": mav.MAV_PARAM_TYPE_INT8,
    "LEVEL_ROLL_LIMIT": mav.MAV_PARAM_TYPE_INT8,
    "ARMING_CHECK": mav.MAV_PARAM_TYPE_INT32,
}
"""ArduPlane's AP_Int* parameters among those served (the MAV<n>_* rates are INT16 too);
every other parameter is an AP_Float (REAL32)."""

MAX_STREAM_RATE_HZ = 50.0
"""ArduPilot's SRx range; also the SITL's default 50 Hz control rate."""

DATA_STREAM_GROUPS: Mapping[int, tuple[str, ...]] = {
    0: ("RAW_SENS", "EXT_STAT", "RC_CHAN", "RAW_CTRL", "POSITION", "EXTRA1", "EXTRA2",
        "EXTRA3"),
    1: ("RAW_SENS",), 2: ("EXT_STAT",), 3: ("RC_CHAN",), 4: ("RAW_CTRL",), 6: ("POSITION",),
    10: ("EXTRA1",), 11: ("EXTRA2",), 12: ("EXTRA3",),
}
"""REQUEST_DATA_STREAM stream_id (MAV_DATA_STREAM) -> the SRx groups it sets, as ArduPilot
maps them (MAV_DATA_STREAM_ALL = 0 sets every telemetry group)."""

_ARMING_CHECK_RANGE = (0.0, 2.0**24)


class VehicleParameters:
    """Autopilot parameters, per-link stream rates and ARMING_CHECK as one named list."""

    def __init__(self, table: ParameterTable, n_links: int) -> None:
        if n_links < 1:
            raise ValueError(f"VehicleParameters needs at least one link, got {n_links}")
        self.table = table
        self.n_links = n_links
        self._streams: dict[str, float] = {}
        for link in range(n_links):
            for group in STREAM_GROUPS:
                self._streams[stream_param_name(link, group)] = DEFAULT_STREAM_RATES_HZ[group]
        self._arming_check = 1.0
        self._names: list[str] = [*table, "ARMING_CHECK", *self._streams]
        self._index = {name: i for i, name in enumerate(self._names)}

    def __len__(self) -> int:
        return len(self._names)

    @property
    def names(self) -> list[str]:
        return list(self._names)

    def index_of(self, name: str) -> int | None:
        return self._index.get(name)

    def name_at(self, index: int) -> str | None:
        return self._names[index] if 0 <= index < len(self._names) else None

    def param_type(self, name: str) -> int:
        """The MAV_PARAM_TYPE ArduPlane sends `name` with."""
        if name in self._streams:
            return int(mav.MAV_PARAM_TYPE_INT16)
        return int(PARAM_TYPES.get(name, mav.MAV_PARAM_TYPE_REAL32))

    def get(self, name: str) -> float | None:
        """The value of `name`, or None when there is no such parameter."""
        if name in self._streams:
            return self._streams[name]
        if name == "ARMING_CHECK":
            return self._arming_check
        if name in self.table:
            return self.table[name]
        return None

    def check(self, name: str, value: float) -> str | None:
        """Why setting `name` to `value` would be refused, or None."""
        if name not in self._index:
            return f"unknown parameter {name!r}"
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return f"{name}: expected a number, got {value!r}"
        if not math.isfinite(value):
            return f"{name}: {value} is not a finite number"
        if name in self._streams:
            if not 0.0 <= value <= MAX_STREAM_RATE_HZ:
                return f"{name}: {value:g} Hz outside [0, {MAX_STREAM_RATE_HZ:g}]"
            return None
        if name == "ARMING_CHECK":
            low, high = _ARMING_CHECK_RANGE
            if not (low <= value <= high and value == int(value)):
                return f"ARMING_CHECK: {value:g} is not a bitmask"
            return None
        return self.table.check(name, float(value))

    def set(self, name: str, value: float) -> None:
        """Set a parameter; ValueError with the reason when refused (nothing changes)."""
        reason = self.check(name, value)
        if reason is not None:
            raise ValueError(reason)
        if self.param_type(name) != mav.MAV_PARAM_TYPE_REAL32:
            value = float(math.trunc(value + math.copysign(0.01, value)))
        if name in self._streams:
            self._streams[name] = float(value)
        elif name == "ARMING_CHECK":
            self._arming_check = float(value)
        else:
            self.table.set(name, float(value))

    def stream_rate_hz(self, link: int, group: str) -> float:
        """MAV<link + 1>_<group>; 0 for groups of links beyond those configured."""
        return self._streams.get(stream_param_name(link, group), 0.0)

    def set_stream_rate_hz(self, link: int, group: str, rate_hz: float) -> None:
        """REQUEST_DATA_STREAM's effect: MAV<link + 1>_<group> = rate (clamped to 0..50 Hz)."""
        name = stream_param_name(link, group)
        if name in self._streams and math.isfinite(rate_hz):
            self._streams[name] = min(max(float(rate_hz), 0.0), MAX_STREAM_RATE_HZ)


def stream_param_name(link: int, group: str) -> str:
    """ArduPilot 4.7's stream-rate parameter name of link index `link` (from 0), e.g.
    MAV1_EXTRA1 for the first."""
    if group not in STREAM_GROUPS:
        raise ValueError(f"unknown stream group {group!r}")
    return f"MAV{link + 1}_{group}"
