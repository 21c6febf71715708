"""The ground-truth log every SITL run writes: one CSV row per logged control period.

Format (docs/truth-log.md): a header row of column names carrying their units, then one row
per logged step. `TRUTH_COLUMNS` come first in that order; the model's own state vector
follows as ``model_<name>`` columns (its names already carry units). Empty fields mean "no
value" (no GUIDED setpoint received yet, no path in GUIDED attitude control) and read back as
NaN. `mode` is the ArduPlane mode name; every other column is a number.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from vision.frames import FloatArray

TRUTH_COLUMNS: tuple[str, ...] = (
    "time_s", "time_boot_ms",
    "north_m", "east_m", "down_m", "altitude_m",
    "vn_mps", "ve_mps", "vd_mps",
    "roll_rad", "pitch_rad", "yaw_rad",
    "p_radps", "q_radps", "r_radps",
    "airspeed_mps", "groundspeed_mps", "course_rad",
    "alpha_rad", "beta_rad", "throttle",
    "wind_n_mps", "wind_e_mps", "wind_d_mps",
    "mode", "mission_item",
    "cmd_roll_rad", "cmd_pitch_rad", "cmd_airspeed_mps",
    "guided_active", "sp_roll_rad", "sp_pitch_rad", "sp_thrust", "sp_received_s",
    "cross_track_m",
)

TEXT_COLUMNS = frozenset({"mode"})


def _format(value: float | int | str | None) -> str:
    if value is None:
        return ""
    if isinstance(value, str):
        return value
    if isinstance(value, (bool, int)):
        return str(int(value))
    if not math.isfinite(value):
        return ""
    return f"{value:.10g}"


class TruthLogWriter:
    """Streams rows to a CSV file; use as a context manager or call `close`."""

    def __init__(self, path: str | Path, model_state_names: Sequence[str]) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.columns: tuple[str, ...] = TRUTH_COLUMNS + tuple(
            f"model_{name}" for name in model_state_names)
        self._file: io.TextIOWrapper | None = self.path.open("w", newline="", encoding="utf-8")
        self._writer = csv.writer(self._file)
        self._writer.writerow(self.columns)
        self.rows = 0

    def write(self, row: Mapping[str, float | int | str | None],
              model_state: Sequence[float]) -> None:
        """One row: `row` holds the TRUTH_COLUMNS (missing = empty), then the model state."""
        if self._file is None:
            raise ValueError(f"truth log {self.path} is closed")
        unknown = set(row) - set(TRUTH_COLUMNS)
        if unknown:
            raise ValueError(f"truth log: unknown columns {sorted(unknown)}")
        if len(model_state) != len(self.columns) - len(TRUTH_COLUMNS):
            raise ValueError("truth log: model state length does not match its names")
        self._writer.writerow([_format(row.get(name)) for name in TRUTH_COLUMNS]
                              + [_format(float(v)) for v in model_state])
        self.rows += 1

    def flush(self) -> None:
        if self._file is not None:
            self._file.flush()

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None

    def __enter__(self) -> TruthLogWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass(frozen=True)
class TruthLog:
    """A truth log read back: numeric columns as float arrays, `mode` as a tuple of names."""

    columns: Mapping[str, FloatArray]
    mode: tuple[str, ...]

    def __getitem__(self, name: str) -> FloatArray:
        try:
            return self.columns[name]
        except KeyError:
            raise KeyError(f"truth log has no column {name!r}") from None

    def __len__(self) -> int:
        return len(self.mode)

    @property
    def names(self) -> tuple[str, ...]:
        return ("mode", *self.columns)


def read_truth_log(path: str | Path) -> TruthLog:
    """Read a truth log written by `TruthLogWriter`; ValueError if it is not one."""
    p = Path(path)
    with p.open(newline="", encoding="utf-8") as handle:
        reader = csv.reader(handle)
        try:
            header = next(reader)
        except StopIteration:
            raise ValueError(f"{p}: empty truth log") from None
        if tuple(header[: len(TRUTH_COLUMNS)]) != TRUTH_COLUMNS:
            raise ValueError(f"{p}: not a truth log (unexpected header)")
        rows = [r for r in reader if r]
    width = len(header)
    for number, r in enumerate(rows, start=2):
        if len(r) != width:
            raise ValueError(f"{p}: line {number} has {len(r)} fields, expected {width}")
    mode_index = header.index("mode")
    columns: dict[str, FloatArray] = {}
    for index, name in enumerate(header):
        if name in TEXT_COLUMNS:
            continue
        columns[name] = np.array([float(r[index]) if r[index] else math.nan for r in rows],
                                 dtype=np.float64)
    return TruthLog(columns, tuple(r[mode_index] for r in rows))
