"""Wind: a steady NED wind plus Dryden turbulence in body axes, for a batch of N aircraft.

Direction conventions: the configuration gives where the wind blows FROM (meteorology,
degrees true); the dynamics use the vector it blows TO. `wind_ned_from_meteo` converts
at the edge.

Gusts follow the Dryden transfer functions of Beard & McLain 1st ed. eq 4.15 (after
MIL-F-8785C), driven by unit white noise, with the low-altitude (50 m) parameters of
their Table 4.1:
    H_u(s) = s_u sqrt(2 Va / L_u) / (s + Va / L_u)
    H_v(s) = s_v sqrt(3 Va / L_v) (s + Va / (sqrt(3) L_v)) / (s + Va / L_v)^2   (w alike)
Each filter is discretised exactly for the step dt: x_{k+1} = Phi x_k + noise with the
noise covariance Q_d = int_0^dt e^{A t} B B^T e^{A^T t} dt (Van Loan), so the gust
statistics (std dev s_u, s_v, s_w) do not depend on dt. Filters start in their
stationary distribution. The filter parameters use one nominal airspeed per model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm, solve_discrete_lyapunov

from vision.frames import FloatArray

_CACHE_SIZE = 32


def wind_ned_from_meteo(speed_mps: float, from_rad: float) -> FloatArray:
    """NED wind vector (blowing TO) of a wind of speed_mps blowing FROM bearing from_rad."""
    if not (math.isfinite(speed_mps) and speed_mps >= 0.0):
        raise ValueError(f"speed_mps must be finite and >= 0, got {speed_mps}")
    if not math.isfinite(from_rad):
        raise ValueError(f"from_rad must be finite, got {from_rad}")
    return np.array([-speed_mps * math.cos(from_rad), -speed_mps * math.sin(from_rad), 0.0])


@dataclass(frozen=True)
class DrydenParams:
    """Std devs (m/s) and scale lengths (m) of the Dryden gust model along body u, v, w."""

    sigma_u_mps: float
    sigma_v_mps: float
    sigma_w_mps: float
    length_u_m: float = 200.0
    length_v_m: float = 200.0
    length_w_m: float = 50.0

    def __post_init__(self) -> None:
        for name in ("sigma_u_mps", "sigma_v_mps", "sigma_w_mps"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0, got {v}")
        for name in ("length_u_m", "length_v_m", "length_w_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"{name} must be positive and finite, got {v}")

    @staticmethod
    def from_intensity(intensity: str) -> DrydenParams:
        """"none", "light" or "moderate": Beard & McLain Table 4.1, altitude 50 m."""
        table = {
            "none": (0.0, 0.0, 0.0),
            "light": (1.06, 1.06, 0.7),
            "moderate": (2.12, 2.12, 1.4),
        }
        if intensity not in table:
            raise ValueError(f"gust intensity must be one of {sorted(table)}, got {intensity!r}")
        su, sv, sw = table[intensity]
        return DrydenParams(su, sv, sw)


def _first_order(a: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    return np.array([[-a]]), np.array([[1.0]]), np.array([[1.0]])


def _second_order(a: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    # (s + a/sqrt3) / (s + a)^2 in controllable canonical form.
    return (np.array([[0.0, 1.0], [-a * a, -2.0 * a]]), np.array([[0.0], [1.0]]),
            np.array([[a / math.sqrt(3.0), 1.0]]))


def _discretise(a_mat: FloatArray, b_mat: FloatArray, dt: float) -> tuple[FloatArray, FloatArray]:
    """(Phi, cholesky(Q_d)) of dx = A x dt + B dW over dt, by Van Loan's block exponential."""
    k = a_mat.shape[0]
    m = np.zeros((2 * k, 2 * k))
    m[:k, :k] = -a_mat
    m[:k, k:] = b_mat @ b_mat.T
    m[k:, k:] = a_mat.T
    e = expm(m * dt)
    phi = e[k:, k:].T
    q = phi @ e[:k, k:]
    q = 0.5 * (q + q.T)
    return phi, np.linalg.cholesky(q)


class GustModel:
    """Dryden gusts (u, v, w body components, m/s) for N aircraft, seeded and vectorised."""

    def __init__(
        self,
        params: DrydenParams,
        n: int,
        airspeed_mps: float,
        seed: int | None = 0,
    ) -> None:
        if not isinstance(n, int) or n < 1:
            raise ValueError(f"n must be a positive integer, got {n!r}")
        if not (math.isfinite(airspeed_mps) and airspeed_mps > 0.0):
            raise ValueError(f"airspeed_mps must be positive and finite, got {airspeed_mps}")
        self.params = params
        self.n = n
        self.airspeed_mps = float(airspeed_mps)
        self._rng = np.random.default_rng(seed)
        va = self.airspeed_mps
        au, av, aw = va / params.length_u_m, va / params.length_v_m, va / params.length_w_m
        self._gains = (
            params.sigma_u_mps * math.sqrt(2.0 * au),
            params.sigma_v_mps * math.sqrt(3.0 * av),
            params.sigma_w_mps * math.sqrt(3.0 * aw),
        )
        self._systems = (_first_order(au), _second_order(av), _second_order(aw))
        self._cache: dict[float, list[tuple[FloatArray, FloatArray]]] = {}
        self._states: list[FloatArray] = []
        self._noise_width = sum(a.shape[0] for a, _, _ in self._systems)
        for a_mat, b_mat, _ in self._systems:
            # Stationary covariance from the continuous Lyapunov limit of a short step.
            phi, lq = _discretise(a_mat, b_mat, 0.01)
            p_inf = solve_discrete_lyapunov(phi, lq @ lq.T)
            chol = np.linalg.cholesky(0.5 * (p_inf + p_inf.T))
            self._states.append(self._rng.standard_normal((n, a_mat.shape[0])) @ chol.T)

    @staticmethod
    def from_intensity(intensity: str, n: int, airspeed_mps: float,
                       seed: int | None = 0) -> GustModel:
        return GustModel(DrydenParams.from_intensity(intensity), n, airspeed_mps, seed)

    def current(self) -> FloatArray:
        """(N, 3) gust velocity in body axes at the present instant."""
        out = np.empty((self.n, 3))
        for i, ((_, _, c_mat), gain, x) in enumerate(
            zip(self._systems, self._gains, self._states, strict=True)
        ):
            out[:, i] = gain * (x @ c_mat[0])
        return out

    def step(self, dt_s: float) -> FloatArray:
        """Advance the filters by dt_s and return the (N, 3) body gust at the new instant."""
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            raise ValueError(f"dt_s must be positive and finite, got {dt_s}")
        # Callers that step by elapsed clock time produce dt values differing in the last
        # bits; a rounded key and a bounded cache keep that from recomputing or growing.
        key = round(dt_s, 9)
        disc = self._cache.get(key)
        if disc is None:
            if len(self._cache) >= _CACHE_SIZE:
                self._cache.pop(next(iter(self._cache)))
            disc = [_discretise(a, b, key) for a, b, _ in self._systems]
            self._cache[key] = disc
        # One draw for the three filters: the generator yields the same numbers as one
        # draw per filter in turn, for a third of the calls.
        n = self.n
        noise = self._rng.standard_normal(n * self._noise_width)
        start = 0
        for i, (phi, lq) in enumerate(disc):
            k = phi.shape[0]
            part = noise[start : start + n * k].reshape(n, k)
            start += n * k
            self._states[i] = self._states[i] @ phi.T + part @ lq.T
        return self.current()
