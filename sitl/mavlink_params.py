"""The parameter list the SITL vehicle serves over MAVLink's parameter protocol.

Three kinds of parameter share one ordered list (the PARAM_VALUE param_index order):

1. the autopilot's `sitl.parameters.ParameterTable` (ROLL_LIMIT_DEG, PTCH_LIM_*, AIRSPEED_*,
   GUID_TIMEOUT, the loop gains ...), whose `set` refuses bad values with a reason;
2. ``SR<n>_<GROUP>`` -- ArduPilot's stream rates (Hz, 0..50) of telemetry group GROUP on
   link n, n being the position of the ``--mavlink`` flag (ArduPilot numbers serial ports the
   same way: SR0 is the first);
3. ``ARMING_CHECK`` -- read by MAVProxy on connection; the SITL has no pre-arm checks to
   switch, so its value (ArduPilot's default, 1 = all) is stored and reported only.

Values travel as MAV_PARAM_TYPE_REAL32, as ArduPilot sends its float parameters.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from sitl.parameters import ParameterTable

STREAM_GROUPS: tuple[str, ...] = (
    "RAW_SENS", "EXT_STAT", "RC_CHAN", "RAW_CTRL", "POSITION", "EXTRA1", "EXTRA2", "EXTRA3",
    "PARAMS", "ADSB",
)
"""ArduPilot's stream groups, in the order of MAV_DATA_STREAM ids 1..12 where they map."""

DEFAULT_STREAM_RATES_HZ: Mapping[str, float] = {
    "RAW_SENS": 0.0, "EXT_STAT": 2.0, "RC_CHAN": 0.0, "RAW_CTRL": 0.0, "POSITION": 4.0,
    "EXTRA1": 4.0, "EXTRA2": 4.0, "EXTRA3": 1.0, "PARAMS": 10.0, "ADSB": 0.0,
}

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
        if name in self._streams:
            self._streams[name] = float(value)
        elif name == "ARMING_CHECK":
            self._arming_check = float(value)
        else:
            self.table.set(name, float(value))

    def stream_rate_hz(self, link: int, group: str) -> float:
        """SR<link>_<group>; 0 for groups of links beyond those configured."""
        return self._streams.get(stream_param_name(link, group), 0.0)

    def set_stream_rate_hz(self, link: int, group: str, rate_hz: float) -> None:
        """REQUEST_DATA_STREAM's effect: SR<link>_<group> = rate (clamped to 0..50 Hz)."""
        name = stream_param_name(link, group)
        if name in self._streams and math.isfinite(rate_hz):
            self._streams[name] = min(max(float(rate_hz), 0.0), MAX_STREAM_RATE_HZ)


def stream_param_name(link: int, group: str) -> str:
    """ArduPilot's stream-rate parameter name, e.g. SR0_EXTRA1."""
    if group not in STREAM_GROUPS:
        raise ValueError(f"unknown stream group {group!r}")
    return f"SR{link}_{group}"
