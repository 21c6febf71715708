"""SixDofBatch: N Aerosonde-class 6-DOF aircraft with their inner loops, an `AircraftBatch`.

Its inner loops (the successive-loop-closure design of Beard & McLain 1st ed. ch. 6) are
`sitl.inner_loops`: physics and loops run at `max_substep_s` (100 Hz) or finer whatever dt
`step` receives.
"""

from __future__ import annotations

import math

import numpy as np

from sitl.aircraft import KinematicState, StabilisedCommand
from sitl.airframe import Airframe
from sitl.batch_input import as_batch_field, check_single_step_inputs, check_step_inputs
from sitl.dynamics import (
    MIN_AIRSPEED_FOR_AERO_MPS,
    STATE_NAMES,
    air_data,
)
from sitl.dynamics_batch import BatchDynamics
from sitl.dynamics_scalar import make_scalar_rk4
from sitl.elementwise import ARRAY_OPS
from sitl.inner_loops import (
    BatchInnerLoops,
    InnerLoopDesign,
    design_inner_loops,
    make_scalar_inner_loops,
)
from sitl.trim import trim
from sitl.wind import GustModel
from vision.frames import FloatArray

_F3 = tuple[float, float, float]
_SingleState = tuple[tuple[float, ...], tuple[float, ...], _F3, _F3, _F3]
"""One aircraft's x (12), delta (4), integrators, gust and wind, as floats."""

def _rudder_override(fraction: FloatArray | None, limit_rad: float, n: int
                     ) -> tuple[FloatArray, FloatArray]:
    """(deflection, weight) arrays of a command's direct rudder demand: weight 1 where it is
    finite. ArduPlane's +1 (full right rudder, nose right) is Beard & McLain's -limit: their
    positive delta_r yaws the nose left (C_n_delta_r < 0)."""
    if fraction is None:
        return np.zeros(n), np.zeros(n)
    values = np.broadcast_to(np.asarray(fraction, dtype=np.float64), (n,))
    finite = np.isfinite(values)
    deflection = -np.clip(np.where(finite, values, 0.0), -1.0, 1.0) * limit_rad
    return deflection, finite.astype(np.float64)


def _rows_view(arr: FloatArray) -> FloatArray:
    """An (N, k) array as the transposed view of a C-contiguous (k, N) copy."""
    return np.ascontiguousarray(arr.T).T


CONTROL_COLUMNS: tuple[str, ...] = ("elevator_rad", "aileron_rad", "rudder_rad", "throttle")


class SixDofBatch:
    """N 6-DOF aircraft started trimmed in level flight, closing their own inner loops."""

    def __init__(
        self,
        n: int,
        airframe: Airframe | None = None,
        *,
        north_m: float | FloatArray = 0.0,
        east_m: float | FloatArray = 0.0,
        altitude_m: float | FloatArray = 100.0,
        yaw_rad: float | FloatArray = 0.0,
        airspeed_mps: float = 25.0,
        initial_wind_ned_mps: FloatArray | None = None,
        gusts: GustModel | None = None,
        design: InnerLoopDesign | None = None,
        max_substep_s: float = 0.01,
    ) -> None:
        if not isinstance(n, int) or n < 1:
            raise ValueError(f"n must be a positive integer, got {n!r}")
        if not (math.isfinite(max_substep_s) and 0.0 < max_substep_s <= 0.01):
            raise ValueError(f"max_substep_s must be in (0, 0.01] s, got {max_substep_s}")
        if gusts is not None and gusts.n != n:
            raise ValueError(f"gusts model is for {gusts.n} aircraft, batch has {n}")
        self._n = n
        self.airframe = airframe if airframe is not None else Airframe.aerosonde()
        self.trim = trim(self.airframe, float(airspeed_mps))
        self.gains = design_inner_loops(self.airframe, self.trim, design)
        self.max_substep_s = max_substep_s
        self._gusts = gusts
        wind = np.zeros((n, 3)) if initial_wind_ned_mps is None else np.broadcast_to(
            np.asarray(initial_wind_ned_mps, dtype=np.float64), (n, 3)).copy()
        if not np.all(np.isfinite(wind)):
            raise ValueError("initial_wind_ned_mps must be finite")
        yaw = as_batch_field(yaw_rad, n, "yaw_rad")
        x = np.tile(self.trim.state, (n, 1))
        x[:, 0] = as_batch_field(north_m, n, "north_m")
        x[:, 1] = as_batch_field(east_m, n, "east_m")
        x[:, 2] = -as_batch_field(altitude_m, n, "altitude_m")
        x[:, 8] = yaw
        # Body velocity over the ground = air-relative trim velocity + wind in body axes.
        theta = self.trim.state[7]
        ct, st, cy, sy = math.cos(theta), math.sin(theta), np.cos(yaw), np.sin(yaw)
        x[:, 3] += ct * (cy * wind[:, 0] + sy * wind[:, 1]) - st * wind[:, 2]
        x[:, 4] += -sy * wind[:, 0] + cy * wind[:, 1]
        x[:, 5] += st * (cy * wind[:, 0] + sy * wind[:, 1]) + ct * wind[:, 2]
        # The arrays are (N, k) views of (k, N) rows, the layout the batch step works on.
        self._x = _rows_view(x)
        self._delta = _rows_view(np.tile(self.trim.delta, (n, 1)))
        self._integrators = _rows_view(np.zeros((n, 3)))
        self._wind = wind
        self._gust = np.zeros((n, 3)) if gusts is None else gusts.current()
        self._batch: tuple[BatchDynamics, BatchInnerLoops] | None = None
        self._scalar_rk4 = make_scalar_rk4(self.airframe)
        d = self.trim.delta
        self._trim_delta = (float(d[0]), float(d[1]), float(d[2]), float(d[3]))
        self._scalar_loops = make_scalar_inner_loops(self.gains, self._trim_delta)
        # `state` is read several times per step (autopilot, wind, telemetry, sensors): it is
        # built once after each step and handed out read-only.
        self._state_cache: KinematicState | None = None
        # One aircraft steps on floats: its (x, delta, integrators, gust, wind) tuples after
        # the last step, written back into the arrays above only when they are read.
        self._single: _SingleState | None = None

    @property
    def n(self) -> int:
        return self._n

    def state_names(self) -> tuple[str, ...]:
        return STATE_NAMES + CONTROL_COLUMNS

    def _flush(self) -> None:
        """Write one aircraft's float state of the last steps into the arrays."""
        if self._single is not None:
            x, delta, integ, gust, wind = self._single
            self._x[0, :] = x
            self._delta[0, :] = delta
            self._integrators[0, :] = integ
            self._gust[0, :] = gust
            self._wind[0, :] = wind
            self._single = None

    def full_state(self) -> FloatArray:
        self._flush()
        return np.hstack([self._x, self._delta])

    @property
    def controls(self) -> FloatArray:
        """(N, 4) last controls applied: elevator, aileron, rudder (rad), throttle."""
        self._flush()
        return self._delta.copy()

    @property
    def state(self) -> KinematicState:
        """The aircraft's state now; its arrays are read-only (shared until the next step)."""
        if self._state_cache is None:
            self._state_cache = self._build_state()
        return self._state_cache

    def _build_state_single(self) -> KinematicState:
        """`_build_state` of one aircraft on floats: the same operations in the same order
        (math.cos / math.sin give numpy's values; arctan2 and arcsin, whose numpy results
        differ from the math module's in the last bit, stay numpy's), one backing array."""
        if self._single is not None:
            x, delta, _, (g0, g1, g2), (wn, we, wd) = self._single
            throttle = delta[3]
        else:
            x = tuple(self._x[0].tolist())
            wn, we, wd = self._wind[0].tolist()
            g0, g1, g2 = self._gust[0].tolist()
            throttle = float(self._delta[0, 3])
        _, _, _, u, v, w, phi, theta, psi, _, _, _ = x
        cr, sr, cp, sp = math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta)
        cy, sy = math.cos(psi), math.sin(psi)
        sr_sp, cr_sp = sr * sp, cr * sp
        r00, r01, r02 = cp * cy, sr_sp * cy - cr * sy, cr_sp * cy + sr * sy
        r10, r11, r12 = cp * sy, sr_sp * sy + cr * cy, cr_sp * sy - sr * cy
        r20, r21, r22 = -sp, sr * cp, cr * cp
        ur = u - (r00 * wn + r10 * we + r20 * wd) - g0
        vr = v - (r01 * wn + r11 * we + r21 * wd) - g1
        wr = w - (r02 * wn + r12 * we + r22 * wd) - g2
        va = math.sqrt(ur * ur + vr * vr + wr * wr)
        va_safe = min(max(va, MIN_AIRSPEED_FOR_AERO_MPS), math.inf)
        angles = np.arctan2(np.array([wr, sy]), np.array([ur, cy]))
        beta = np.arcsin(np.array([min(max(vr / va_safe, -1.0), 1.0)]))
        buf = np.array([
            x[0], x[1], x[2],
            cp * cy * u + (sr * sp * cy - cr * sy) * v + (cr * sp * cy + sr * sy) * w,
            cp * sy * u + (sr * sp * sy + cr * cy) * v + (cr * sp * sy - sr * cy) * w,
            -sp * u + sr * cp * v + cr * cp * w,
            phi, theta, float(angles[1]), x[9], x[10], x[11], va, float(angles[0]),
            float(beta[0]), throttle,
        ])
        buf.setflags(write=False)
        return KinematicState(
            buf[0:1], buf[1:2], buf[2:3], buf[3:6].reshape(1, 3), buf[6:7], buf[7:8],
            buf[8:9], buf[9:10], buf[10:11], buf[11:12], buf[12:13], buf[13:14], buf[14:15],
            buf[15:16])

    def _build_state(self) -> KinematicState:
        if self._n == 1:
            return self._build_state_single()
        self._flush()
        x = self._x
        cols = tuple(x[:, i] for i in range(12))
        va, alpha, beta, _, _, _ = air_data(
            cols, (self._wind[:, 0], self._wind[:, 1], self._wind[:, 2]),
            (self._gust[:, 0], self._gust[:, 1], self._gust[:, 2]), ARRAY_OPS)
        u, v, w = x[:, 3], x[:, 4], x[:, 5]
        cr, sr, cp, sp = np.cos(x[:, 6]), np.sin(x[:, 6]), np.cos(x[:, 7]), np.sin(x[:, 7])
        cy, sy = np.cos(x[:, 8]), np.sin(x[:, 8])
        vel = np.column_stack([
            cp * cy * u + (sr * sp * cy - cr * sy) * v + (cr * sp * cy + sr * sy) * w,
            cp * sy * u + (sr * sp * sy + cr * cy) * v + (cr * sp * sy - sr * cy) * w,
            -sp * u + sr * cp * v + cr * cp * w,
        ])
        fields = [x[:, 0].copy(), x[:, 1].copy(), x[:, 2].copy(), vel, x[:, 6].copy(),
                  x[:, 7].copy(), np.arctan2(sy, cy), x[:, 9].copy(), x[:, 10].copy(),
                  x[:, 11].copy(), np.array(va), np.array(alpha), np.array(beta),
                  self._delta[:, 3].copy()]
        for arr in fields:
            arr.setflags(write=False)
        return KinematicState(*fields)

    def step(self, command: StabilisedCommand, wind_ned_mps: FloatArray, dt_s: float) -> None:
        self._state_cache = None
        if self._n == 1:
            self._step_scalar(*check_single_step_inputs(command, wind_ned_mps, dt_s), dt_s,
                              _rudder_override(command.rudder_fraction,
                                               self.gains.rudder_limit_rad, 1))
            return
        roll_c, pitch_c, va_c, wind = check_step_inputs(command, wind_ned_mps, dt_s, self._n)
        if np.any(va_c <= 0.0):
            raise ValueError(f"command.airspeed_mps must be positive, got {va_c}")
        substeps = max(1, math.ceil(dt_s / self.max_substep_s - 1e-9))
        rudder = (None if command.rudder_fraction is None else _rudder_override(
            command.rudder_fraction, self.gains.rudder_limit_rad, self._n))
        self._step_array(roll_c, pitch_c, va_c, wind, dt_s / substeps, substeps, rudder)
        self._wind = wind
        if not np.isfinite(self._x).all():
            bad = np.flatnonzero(~np.all(np.isfinite(self._x), axis=1))
            raise ValueError(f"aircraft {bad.tolist()} left the valid flight envelope")

    def _step_scalar(self, roll_c: float, pitch_c: float, va_c: float,
                     w: tuple[float, float, float], dt_s: float,
                     rudder: tuple[FloatArray, FloatArray]) -> None:
        if va_c <= 0.0:
            raise ValueError(f"command.airspeed_mps must be positive, got {va_c}")
        substeps = max(1, math.ceil(dt_s / self.max_substep_s - 1e-9))
        h = dt_s / substeps
        cmd = (roll_c, pitch_c, va_c)
        override = (float(rudder[0][0]), float(rudder[1][0]))
        if self._single is not None:
            x, delta, integ3, gust, _ = self._single
        else:
            x = tuple(self._x[0].tolist())
            g0, g1, g2 = self._gust[0].tolist()
            gust = (g0, g1, g2)
            i0, i1, i2 = self._integrators[0].tolist()
            integ3 = (i0, i1, i2)
            delta = tuple(self._delta[0].tolist())
        integ = integ3
        loops, rk4 = self._scalar_loops, self._scalar_rk4
        for _ in range(substeps):
            delta, integ = loops(x, w, gust, cmd, integ, h, override)
            x = rk4(x, delta, w, gust, h)
            if self._gusts is not None:
                g = self._gusts.step(h)
                gust = (float(g[0, 0]), float(g[0, 1]), float(g[0, 2]))
        if not all(map(math.isfinite, x)):
            raise ValueError("aircraft [0] left the valid flight envelope")
        self._single = (tuple(x), tuple(delta), integ, gust, w)

    def _step_array(self, roll_c: FloatArray, pitch_c: FloatArray, va_c: FloatArray,
                    wind: FloatArray, h: float, substeps: int,
                    rudder: tuple[FloatArray, FloatArray] | None) -> None:
        if self._batch is None:
            self._batch = (BatchDynamics(self.airframe, self._n),
                           BatchInnerLoops(self.gains, self._trim_delta, self._n))
        dyn, loops = self._batch
        x, delta, integ = self._x.T, self._delta.T, self._integrators.T
        cmd = (roll_c, pitch_c, va_c)
        wind_rows = wind.T
        dyn.set_air(wind_rows, self._gust.T)
        sin, cos = dyn.sin, dyn.cos
        for _ in range(substeps):
            dyn.air(x)
            loops(x, sin[0], cos[1], dyn.va, dyn.beta, cmd, integ, h, rudder, delta)
            dyn.set_controls(delta)
            dyn.rk4(x, h, x)
            if self._gusts is not None:
                self._gust = self._gusts.step(h)
                dyn.set_air(wind_rows, self._gust.T)
