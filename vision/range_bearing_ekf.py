"""Range/bearing EKF of seed section 3.4 (eq 3.30-3.33, with the erratum), its two-obstacle
form, and the wind-aware target-tracking form of Chapter 4 (eq 4.7-4.8).

State: for each of ``n_objects`` objects, (rho, eta): horizontal range (m) and bearing from
the camera's mount azimuth (rad, positive to the right). Input: an `InertialSample`
(airspeed, roll or heading rate, heading, wind). Measurement: a `BearingMeasurement` with the
bearing eta, optionally the bearing rate eta_dot (the seed's eq 3.31 measures both), and
optionally the angular size when the object radius is known; or, for an object cut by the
image border, the bearing of its one visible edge, eta -+ asin(R / rho), which ties range and
bearing together where the size says nothing. For an object standing on flat ground, the
depression of its foot below the horizontal, atan(H / (rho - R)) from a camera H above the
ground, measures range independently of the radius and of the patch's width (a patch that
merges two posts is as wide as both, but its lowest point is the nearer one's foot).

Relative kinematics (derived, one formula for both chapters). With the line-of-sight azimuth
lambda = psi + a + eta (a = camera azimuth), the aircraft's ground velocity
Va (cos psi, sin psi) + (w_n, w_e) (wind blowing TO), and a static object:

    c = Va cos(a + eta) + w_n cos(lambda) + w_e sin(lambda)     (closing speed)
    s = Va sin(a + eta) + w_n sin(lambda) - w_e cos(lambda)     (crossing speed)
    rho_dot = -c,     eta_dot = s / rho - psi_dot,     psi_dot = g/V tan(phi)

* a = 0, no wind: rho_dot = -V cos(eta), eta_dot = (V/rho) sin(eta) - g/V tan(phi): seed
  eq 3.4-3.5. Erratum: eq 3.30's first row prints (V/rho) cos(eta); the Jacobian
  d/dx = [[0, s], [-s/rho^2, c/rho]] reduces to eq 3.32, which already matches the correct
  model (tested against finite differences).
* a = +pi/2 (camera out of the right wing) with wind (V_w, chi_w):
  rho_dot = Va sin(eta) + V_w sin(eta + psi - chi_w),
  eta_dot = (Va cos(eta) + V_w cos(eta + psi - chi_w)) / rho - psi_dot.
  These are seed eq 4.7-4.8 with eta_seed = -eta: the seed measures the chapter-4 bearing
  positive toward the nose, the house convention is positive to the right of the optical
  axis, which for a right-wing camera is toward the tail.

Discretisation: explicit Euler sub-steps of at most ``max_step_s``; the transition Jacobian
is the exact Jacobian of that discrete map (product of I + A dt), so the filter is a
consistent EKF of the discrete model. `predict` and `update` are pure functions of
(x, P, ...) so the OOSM replay (vision.oosm) can call them again.

Covariance algebra. The reference is filterpy's (`filterpy.kalman.predict` / `update`,
Joseph form), used as is for two or more objects and when ``use_filterpy=True``. For the
single-object filter -- the one the ground station runs, and which the OOSM replay calls
dozens of times per late measurement -- `predict` and `update` take a closed-form path over
plain floats (2x2 products, scalar-measurement Joseph updates), about 10x cheaper than the
numpy/filterpy calls whose per-call overhead dwarfs a 2x2 product. The update processes the
rows of z one at a time: with the diagonal R used here, sequential scalar updates with the
rows linearised at the prior give the same posterior as the batch update, and the sum of
the normalised sequential innovations nu_i^2 / s_i is the batch Mahalanobis distance
y' S^-1 y used by the gate. Tests check the fast path against filterpy to 1e-12 (relative
to the covariance's scale) over random states, covariances, inputs and measurements
(tests/vision/test_range_bearing_ekf.py).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property, lru_cache

import numpy as np
from scipy.special import gammaincinv

from vision.frames import FloatArray
from vision.geometry import range_from_angular_size
from vision.messages import BearingMeasurement, InertialSample


@dataclass(frozen=True)
class RelativeModel:
    """Which relative-kinematics model the filter runs.

    camera_azimuth_rad: 0 for the forward obstacle camera (ch. 3), +pi/2 for the side camera.
    object_radius_m: radius of the observed cylinder when known (enables the size measurement).
    """

    camera_azimuth_rad: float = 0.0
    n_objects: int = 1
    object_radius_m: float | None = None
    min_range_m: float = 1.0
    max_step_s: float = 0.05

    def __post_init__(self) -> None:
        if not math.isfinite(self.camera_azimuth_rad):
            raise ValueError("camera_azimuth_rad must be finite")
        if self.n_objects < 1:
            raise ValueError(f"n_objects must be >= 1, got {self.n_objects}")
        if self.object_radius_m is not None and not (
            math.isfinite(self.object_radius_m) and self.object_radius_m > 0
        ):
            raise ValueError(f"object_radius_m must be > 0, got {self.object_radius_m}")
        if not (math.isfinite(self.min_range_m) and self.min_range_m > 0):
            raise ValueError(f"min_range_m must be > 0, got {self.min_range_m}")
        if not (math.isfinite(self.max_step_s) and self.max_step_s > 0):
            raise ValueError(f"max_step_s must be > 0, got {self.max_step_s}")

    @property
    def dim_x(self) -> int:
        return 2 * self.n_objects


@dataclass(frozen=True)
class NoiseModel:
    """Process noise spectral densities (white accelerations on rho and eta) and the prior."""

    range_psd_m2ps: float = 0.5
    bearing_psd_rad2ps: float = 2e-4
    initial_range_m: float = 70.0
    initial_range_std_m: float = 40.0

    def __post_init__(self) -> None:
        for name in ("range_psd_m2ps", "bearing_psd_rad2ps", "initial_range_m",
                     "initial_range_std_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"NoiseModel.{name} must be finite and > 0, got {value}")


def _wrap(angle: FloatArray | float) -> FloatArray:
    return np.asarray((np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi, dtype=np.float64)


def closing_crossing(
    range_bearing: FloatArray, u: InertialSample, camera_azimuth_rad: float
) -> tuple[FloatArray, FloatArray]:
    """(c, s): closing and crossing speeds of each object (see the module docstring)."""
    # Scalar math per object: the filter has one or two objects, where numpy's per-call
    # overhead costs more than the arithmetic.
    va, wn, we = u.airspeed_mps, u.wind_north_mps, u.wind_east_mps
    cs: list[float] = []
    ss: list[float] = []
    for eta in range_bearing[1::2].tolist():
        look = camera_azimuth_rad + eta
        los = u.heading_rad + look
        cl, sl = math.cos(los), math.sin(los)
        cs.append(va * math.cos(look) + wn * cl + we * sl)
        ss.append(va * math.sin(look) + wn * sl - we * cl)
    return np.array(cs), np.array(ss)


def _closing_crossing_single(
    eta: float, u: InertialSample, camera_azimuth_rad: float
) -> tuple[float, float]:
    """`closing_crossing` of one object, as floats."""
    look = camera_azimuth_rad + eta
    los = u.heading_rad + look
    cl, sl = math.cos(los), math.sin(los)
    return (u.airspeed_mps * math.cos(look) + u.wind_north_mps * cl + u.wind_east_mps * sl,
            u.airspeed_mps * math.sin(look) + u.wind_north_mps * sl - u.wind_east_mps * cl)


def _derivative_and_jacobian(
    x: FloatArray, u: InertialSample, model: RelativeModel
) -> tuple[FloatArray, FloatArray]:
    c, s = closing_crossing(x, u, model.camera_azimuth_rad)
    rho = x[0::2]
    f = np.empty_like(x)
    f[0::2] = -c
    f[1::2] = s / rho - u.turn_rate_radps
    a = np.zeros((model.dim_x, model.dim_x))
    for i in range(model.n_objects):
        si, ci, ri = float(s[i]), float(c[i]), float(rho[i])
        a[2 * i, 2 * i + 1] = si
        a[2 * i + 1, 2 * i] = -si / (ri * ri)
        a[2 * i + 1, 2 * i + 1] = ci / ri
    return f, a


def state_derivative(x: FloatArray, u: InertialSample, model: RelativeModel) -> FloatArray:
    """f(x, u): rho_dot = -c, eta_dot = s / rho - psi_dot for every object (eq 3.30 corrected)."""
    return _derivative_and_jacobian(x, u, model)[0]


def state_jacobian(x: FloatArray, u: InertialSample, model: RelativeModel) -> FloatArray:
    """df/dx, block diagonal: [[0, s], [-s/rho^2, c/rho]] per object (eq 3.32 when a = 0)."""
    return _derivative_and_jacobian(x, u, model)[1]


def discrete_transition(
    x: FloatArray, u: InertialSample, dt_s: float, model: RelativeModel
) -> tuple[FloatArray, FloatArray]:
    """(x(t + dt), F): Euler sub-steps of at most max_step_s and the Jacobian of that map."""
    steps = max(1, math.ceil(dt_s / model.max_step_s - 1e-9))
    h = dt_s / steps
    eye = np.eye(model.dim_x)
    f_total: FloatArray | None = None
    xk = x
    for _ in range(steps):
        deriv, jac = _derivative_and_jacobian(xk, u, model)
        xk = xk + deriv * h
        xk[1::2] = _wrap(xk[1::2])
        f_step = eye + jac * h
        f_total = f_step if f_total is None else f_step @ f_total
    assert f_total is not None
    return xk, f_total


def _wrap_float(angle: float) -> float:
    # The same float operations as _wrap, so both paths wrap identically.
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


_Cov2 = tuple[float, float, float, float]  # (P00, P01, P10, P11)


FlatInputs = tuple[float, float, float, float, float]
"""An `InertialSample` as the prediction reads it: (Va, wind N, wind E, psi, psi_dot)."""

FlatPredictor = Callable[[tuple[float, float], "_Cov2", FlatInputs, float],
                         tuple[tuple[float, float], "_Cov2"]]


def flat_inputs(u: InertialSample) -> FlatInputs:
    """The floats of u the closed-form prediction uses (turn rate resolved once)."""
    return (u.airspeed_mps, u.wind_north_mps, u.wind_east_mps, u.heading_rad,
            u.turn_rate_radps)


def make_flat_predictor(model: RelativeModel, q_range: float, q_bearing: float
                        ) -> FlatPredictor:
    """The single-object prediction on floats, predict(x, P, inputs, dt_s) -> (x, P) with
    x = (rho, eta), P = (P00, P01, P10, P11), inputs from `flat_inputs`: `discrete_transition`
    and filterpy's F P F' + Q written out for the 2x2 case (same model, same sub-steps, the
    same numbers). Raises ValueError as `RangeBearingEkf.predict` does."""
    az, max_step, min_range = model.camera_azimuth_rad, model.max_step_s, model.min_range_m
    cos, sin, ceil, isfinite = math.cos, math.sin, math.ceil, math.isfinite
    pi, two_pi = math.pi, 2.0 * math.pi

    def predict(x: tuple[float, float], p: _Cov2, inputs: FlatInputs, dt_s: float
                ) -> tuple[tuple[float, float], _Cov2]:
        if not dt_s > 0.0:
            if dt_s == 0.0:
                return x, p
            raise ValueError(f"dt must be finite and >= 0, got {dt_s}")
        va, wn, we, psi, psi_dot = inputs
        rho, eta = x
        try:
            steps = ceil(dt_s / max_step - 1e-9)
            if steps <= 1:
                # One sub-step: F_total = F_step, the general loop's products with the
                # identity (1.0 * a and a + 0.0 are exact) left out.
                h = dt_s
                look = az + eta
                los = psi + look
                cl, sl = cos(los), sin(los)
                c = va * cos(look) + wn * cl + we * sl
                s = va * sin(look) + wn * sl - we * cl
                f01 = s * h
                f10 = -s / (rho * rho) * h
                f11 = 1.0 + c / rho * h
                rho, eta = rho + -c * h, (eta + (s / rho - psi_dot) * h + pi) % two_pi - pi
                p00, p01, p10, p11 = p
                g00, g01 = p00 + f01 * p10, p01 + f01 * p11
                g10, g11 = f10 * p00 + f11 * p10, f10 * p01 + f11 * p11
                p = (g00 + g01 * f01 + q_range * dt_s, g00 * f10 + g01 * f11,
                     g10 + g11 * f01, g10 * f10 + g11 * f11 + q_bearing * dt_s)
            else:
                h = dt_s / steps
                # F_total, accumulated as F_step @ F_total.
                f00, f01, f10, f11 = 1.0, 0.0, 0.0, 1.0
                for _ in range(steps):
                    look = az + eta
                    los = psi + look
                    cl, sl = cos(los), sin(los)
                    c = va * cos(look) + wn * cl + we * sl
                    s = va * sin(look) + wn * sl - we * cl
                    a01 = s * h
                    a10 = -s / (rho * rho) * h
                    a11 = 1.0 + c / rho * h
                    # eta wrapped as _wrap_float does, inlined.
                    rho, eta = rho + -c * h, (eta + (s / rho - psi_dot) * h + pi) % two_pi - pi
                    f00, f01, f10, f11 = (
                        f00 + a01 * f10, f01 + a01 * f11, a10 * f00 + a11 * f10,
                        a10 * f01 + a11 * f11,
                    )
                p00, p01, p10, p11 = p
                # (F P) F' + Q, the order filterpy multiplies in.
                g00, g01 = f00 * p00 + f01 * p10, f00 * p01 + f01 * p11
                g10, g11 = f10 * p00 + f11 * p10, f10 * p01 + f11 * p11
                p = (g00 * f00 + g01 * f01 + q_range * dt_s, g00 * f10 + g01 * f11,
                     g10 * f00 + g11 * f01, g10 * f10 + g11 * f11 + q_bearing * dt_s)
        except (ArithmeticError, ValueError) as exc:  # 1/rho at rho = 0, cos(inf), ...
            raise ValueError("prediction is not finite") from exc
        if rho < min_range:
            raise ValueError(f"range estimate fell below {min_range} m")
        if not isfinite(rho + eta + p[0] + p[1] + p[2] + p[3]):
            raise ValueError("prediction is not finite")
        return (rho, eta), p

    return predict


def _update_single(
    rho: float, eta: float, p: _Cov2, rows: list[tuple[float, float, float, float]],
) -> tuple[float, float, _Cov2, float]:
    """Sequential scalar Joseph updates of (rho, eta, P) with measurement rows
    (h_rho, h_eta, innovation at the prior, variance); returns the posterior and the
    Mahalanobis distance squared of the whole measurement (see the module docstring)."""
    p00, p01, p10, p11 = p
    d_rho = d_eta = 0.0  # posterior minus prior
    d2 = 0.0
    for h0, h1, y, r in rows:
        ph0 = p00 * h0 + p01 * h1  # P H'
        ph1 = p10 * h0 + p11 * h1
        s = h0 * (p00 * h0 + p10 * h1) + h1 * (p01 * h0 + p11 * h1) + r  # H P H' + R
        k0, k1 = ph0 / s, ph1 / s
        nu = y - (h0 * d_rho + h1 * d_eta)
        d2 += nu * nu / s
        d_rho += k0 * nu
        d_eta += k1 * nu
        # Joseph form (I - K H) P (I - K H)' + K R K'.
        a00, a01, a10, a11 = 1.0 - k0 * h0, -k0 * h1, -k1 * h0, 1.0 - k1 * h1
        b00, b01 = a00 * p00 + a01 * p10, a00 * p01 + a01 * p11
        b10, b11 = a10 * p00 + a11 * p10, a10 * p01 + a11 * p11
        p00 = b00 * a00 + b01 * a01 + k0 * r * k0
        p01 = b00 * a10 + b01 * a11 + k0 * r * k1
        p10 = b10 * a00 + b11 * a01 + k1 * r * k0
        p11 = b10 * a10 + b11 * a11 + k1 * r * k1
    return rho + d_rho, _wrap_float(eta + d_eta), (p00, p01, p10, p11), d2


def _cov2(P: FloatArray) -> _Cov2:
    (p00, p01), (p10, p11) = P.tolist()
    return float(p00), float(p01), float(p10), float(p11)


def _edge_fusable(rho: float, radius: float | None, edge_sign: int) -> bool:
    """An edge bearing needs the radius and a range outside the cylinder to mean anything."""
    return edge_sign == 0 or (radius is not None and rho > radius)


def _edge_offset(rho: float, radius: float | None, edge_sign: int) -> tuple[float, float]:
    """(h, dh/drho) of an edge's offset from the centre bearing: an edge bearing is
    eta + sign asin(R / rho) (the tangent from the camera to a cylinder of radius R, seed
    Fig 3.3), whose derivative in range is -sign R / (rho sqrt(rho^2 - R^2)); (0, 0) for the
    centre (sign 0). ValueError where `_edge_fusable` is False."""
    if edge_sign == 0:
        return 0.0, 0.0
    if radius is None or not rho > radius:
        raise ValueError("an edge bearing needs the object's radius and a range beyond it")
    return (edge_sign * math.asin(radius / rho),
            -edge_sign * radius / (rho * math.sqrt(rho * rho - radius * radius)))


def _foot_depression(rho: float, radius: float | None, height_m: float
                     ) -> tuple[float, float] | None:
    """(h, dh/drho) of the depression of a standing cylinder's foot: its base's nearest
    point lies d = rho - R away horizontally (R = 0 without a radius), seen atan(H / d)
    below the horizontal from a camera H above the ground, with derivative -H / (d^2 + H^2).
    None inside the base (d <= 0), where the foot is under the camera."""
    d = rho - (radius or 0.0)
    if not d > 0.0:
        return None
    return math.atan2(height_m, d), -height_m / (d * d + height_m * height_m)


@lru_cache(maxsize=64)
def gate_threshold(probability: float, dof: int) -> float:
    """Chi-square quantile: the largest Mahalanobis distance squared accepted by the gate,
    F^-1(p; k) = 2 P^-1(k/2, p) with P the regularised lower incomplete gamma function (what
    scipy.stats.chi2.ppf evaluates, to the bit, without importing scipy.stats)."""
    if not (0.0 <= probability <= 1.0 and dof >= 1):
        raise ValueError(f"gate_threshold needs 0 <= probability <= 1 and dof >= 1, "
                         f"got {probability}, {dof}")
    return float(2.0 * gammaincinv(dof / 2, probability))


@dataclass(frozen=True)
class UpdateResult:
    x: FloatArray
    P: FloatArray
    accepted: bool
    mahalanobis_sq: float


@dataclass(frozen=True)
class RangeBearingEkf:
    """The functional EKF core: a frozen configuration with pure predict / update methods.

    use_filterpy: run filterpy's covariance algebra even for one object (the reference the
    closed-form single-object path is tested against; module docstring).
    """

    model: RelativeModel = RelativeModel()
    noise: NoiseModel = NoiseModel()
    gate_probability: float = 0.9973
    use_filterpy: bool = False

    def __post_init__(self) -> None:
        if not (0.0 < self.gate_probability < 1.0):
            raise ValueError(f"gate_probability must be in (0, 1), got {self.gate_probability}")

    def predict(
        self, x: FloatArray, P: FloatArray, u: InertialSample, dt_s: float
    ) -> tuple[FloatArray, FloatArray]:
        """Propagate (x, P) over dt_s >= 0 under input u (held constant over the interval).

        Raises ValueError when a range would fall below model.min_range_m (the 1/rho model
        is singular there) or the result is not finite: the caller declares the track lost.
        """
        if not (math.isfinite(dt_s) and dt_s >= 0.0):
            raise ValueError(f"dt must be finite and >= 0, got {dt_s}")
        if dt_s == 0.0:
            return x, P
        if self.model.n_objects == 1 and not self.use_filterpy:
            return self._predict_fast(x, P, u, dt_s)
        x_new, f = discrete_transition(x, u, dt_s, self.model)
        q = np.zeros((self.model.dim_x, self.model.dim_x))
        q[0::2, 0::2] = np.eye(self.model.n_objects) * self.noise.range_psd_m2ps * dt_s
        q[1::2, 1::2] = np.eye(self.model.n_objects) * self.noise.bearing_psd_rad2ps * dt_s
        # Imported here, not at the top: filterpy pulls in scipy.stats (about 1 s of start-up
        # for every daemon, SITL and sweep worker) and only the multi-object path needs it.
        from filterpy.kalman import predict as kf_predict

        _, p_new = kf_predict(x, P, f, q)
        if float(x_new[0::2].min()) < self.model.min_range_m:
            raise ValueError(f"range estimate fell below {self.model.min_range_m} m")
        if not math.isfinite(float(x_new.sum()) + float(p_new.sum())):
            raise ValueError("prediction is not finite")
        return x_new, np.asarray(p_new, dtype=np.float64)

    def _predict_fast(
        self, x: FloatArray, P: FloatArray, u: InertialSample, dt_s: float
    ) -> tuple[FloatArray, FloatArray]:
        (rho, eta), p = self.predict_flat((float(x[0]), float(x[1])), _cov2(P), u, dt_s)
        return np.array([rho, eta]), np.array([[p[0], p[1]], [p[2], p[3]]])

    def predict_flat(
        self, x: tuple[float, float], p: _Cov2, u: InertialSample, dt_s: float
    ) -> tuple[tuple[float, float], _Cov2]:
        """`predict` of the single-object filter on floats: x = (rho, eta), P as
        (P00, P01, P10, P11). The same numbers as `predict`, without building arrays; the
        OOSM replay calls `flat_predictor` itself, once per replayed sample."""
        if self.model.n_objects != 1:
            raise ValueError("predict_flat is the single-object filter's")
        return self.flat_predictor(x, p, flat_inputs(u), dt_s)

    @cached_property
    def flat_predictor(self) -> FlatPredictor:
        """`make_flat_predictor` of this filter's model and noise (built once)."""
        return make_flat_predictor(self.model, self.noise.range_psd_m2ps,
                                   self.noise.bearing_psd_rad2ps)

    def measurement_model(
        self, x: FloatArray, z: BearingMeasurement, u: InertialSample
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """(innovation y, H, R, h(x)) for the components present in z (eq 3.31, 3.33).

        Rows: bearing rate eta_dot = s/rho - psi_dot (if given), bearing eta (or an edge's,
        eta -+ asin(R/rho), `_edge_offset`), angular size 2 asin(R/rho) (if given and the
        radius is known), the foot's depression (if given and the range is outside the base,
        `_foot_depression`). ValueError for an edge bearing the state cannot explain (no radius,
        or a range inside the cylinder).
        """
        i = z.object_index
        if i >= self.model.n_objects:
            raise ValueError(f"object_index {i} out of range for {self.model.n_objects} objects")
        rho, eta = float(x[2 * i]), float(x[2 * i + 1])
        rows: list[FloatArray] = []
        pred: list[float] = []
        meas: list[float] = []
        var: list[float] = []
        if z.bearing_rate_radps is not None:
            c, s = closing_crossing(x, u, self.model.camera_azimuth_rad)
            row = np.zeros(self.model.dim_x)
            row[2 * i] = -s[i] / rho**2
            row[2 * i + 1] = c[i] / rho
            rows.append(row)
            pred.append(float(s[i] / rho - u.turn_rate_radps))
            meas.append(z.bearing_rate_radps)
            var.append(z.bearing_rate_std_radps**2)
        row = np.zeros(self.model.dim_x)
        row[2 * i + 1] = 1.0
        radius = self.model.object_radius_m
        edge, d_edge = _edge_offset(rho, radius, z.edge_sign)
        row[2 * i] = d_edge
        rows.append(row)
        pred.append(eta + edge)
        meas.append(z.bearing_rad)
        var.append(z.bearing_std_rad**2)
        if z.size_rad is not None and radius is not None and rho > radius:
            row = np.zeros(self.model.dim_x)
            row[2 * i] = -2.0 * radius / (rho * math.sqrt(rho * rho - radius * radius))
            rows.append(row)
            pred.append(2.0 * math.asin(radius / rho))
            meas.append(z.size_rad)
            var.append(z.size_std_rad**2)
        foot = None if z.base_depression_rad is None else _foot_depression(
            rho, radius, z.camera_height_m)
        if foot is not None:
            assert z.base_depression_rad is not None
            row = np.zeros(self.model.dim_x)
            row[2 * i] = foot[1]
            rows.append(row)
            pred.append(foot[0])
            meas.append(z.base_depression_rad)
            var.append(z.base_depression_std_rad**2)
        h_mat = np.vstack(rows)
        hx = np.array(pred)
        y = np.array(meas) - hx
        bearing_row = 1 if z.bearing_rate_radps is not None else 0
        y[bearing_row] = float(_wrap(y[bearing_row]))
        return y, h_mat, np.diag(var), hx

    def update(
        self, x: FloatArray, P: FloatArray, z: BearingMeasurement, u: InertialSample
    ) -> UpdateResult:
        """Correct (x, P) with z; reject it (x, P unchanged) if its Mahalanobis distance
        y' S^-1 y exceeds the chi-square quantile gate_probability for dim(z) dof."""
        if self.model.n_objects == 1 and not self.use_filterpy:
            return self._update_fast(x, P, z, u)
        if not _edge_fusable(float(x[2 * z.object_index]), self.model.object_radius_m,
                             z.edge_sign):
            return UpdateResult(x, P, False, math.inf)
        y, h_mat, r_mat, _ = self.measurement_model(x, z, u)
        s_mat = h_mat @ P @ h_mat.T + r_mat
        d2 = float(y @ np.linalg.solve(s_mat, y))
        if not math.isfinite(d2) or d2 > gate_threshold(self.gate_probability, len(y)):
            return UpdateResult(x, P, False, d2)
        # filterpy's linear update computes y = z - H x; feeding z' = y + H x makes its
        # residual the EKF's nonlinear (and angle-wrapped) innovation.
        from filterpy.kalman import update as kf_update  # here, not at the top: see predict

        x_new, p_new = kf_update(x, P, y + h_mat @ x, r_mat, h_mat)
        x_new = np.asarray(x_new, dtype=np.float64)
        x_new[1::2] = _wrap(x_new[1::2])
        p_new = np.asarray(p_new, dtype=np.float64)
        if (
            not math.isfinite(float(x_new.sum()) + float(p_new.sum()))
            or float(x_new[0::2].min()) < self.model.min_range_m
        ):
            return UpdateResult(x, P, False, d2)
        return UpdateResult(x_new, p_new, True, d2)

    def _update_fast(
        self, x: FloatArray, P: FloatArray, z: BearingMeasurement, u: InertialSample
    ) -> UpdateResult:
        xf, p, accepted, d2 = self.update_flat((float(x[0]), float(x[1])), _cov2(P), z, u)
        if not accepted:
            return UpdateResult(x, P, False, d2)
        return UpdateResult(np.array(xf), np.array([[p[0], p[1]], [p[2], p[3]]]), True, d2)

    def update_flat(
        self, x: tuple[float, float], p: _Cov2, z: BearingMeasurement, u: InertialSample
    ) -> tuple[tuple[float, float], _Cov2, bool, float]:
        """`update` of the single-object filter on floats (see `predict_flat`):
        (x, P, accepted, Mahalanobis distance squared); x and P unchanged when gated."""
        if z.object_index >= 1 or self.model.n_objects != 1:
            raise ValueError(f"object_index {z.object_index} out of range for 1 objects")
        rho, eta = x
        if not _edge_fusable(rho, self.model.object_radius_m, z.edge_sign):
            return x, p, False, math.inf
        # Rows (dh/drho, dh/deta, innovation, variance) in measurement_model's order.
        rows: list[tuple[float, float, float, float]] = []
        if z.bearing_rate_radps is not None:
            c, s = _closing_crossing_single(eta, u, self.model.camera_azimuth_rad)
            rows.append((-s / rho**2, c / rho,
                         z.bearing_rate_radps - (s / rho - u.turn_rate_radps),
                         z.bearing_rate_std_radps**2))
        radius = self.model.object_radius_m
        edge, d_edge = _edge_offset(rho, radius, z.edge_sign)
        rows.append((d_edge, 1.0, _wrap_float(z.bearing_rad - eta - edge), z.bearing_std_rad**2))
        if z.size_rad is not None and radius is not None and rho > radius:
            rows.append((-2.0 * radius / (rho * math.sqrt(rho * rho - radius * radius)), 0.0,
                         z.size_rad - 2.0 * math.asin(radius / rho), z.size_std_rad**2))
        if z.base_depression_rad is not None:
            foot = _foot_depression(rho, radius, z.camera_height_m)
            if foot is not None:
                rows.append((foot[1], 0.0, z.base_depression_rad - foot[0],
                             z.base_depression_std_rad**2))
        try:
            rho_new, eta_new, p_new, d2 = _update_single(rho, eta, p, rows)
        except ArithmeticError:  # a zero innovation variance: nothing sensible to fuse
            return x, p, False, math.inf
        if not math.isfinite(d2) or d2 > gate_threshold(self.gate_probability, len(rows)):
            return x, p, False, d2
        if (
            not math.isfinite(rho_new + eta_new + p_new[0] + p_new[1] + p_new[2] + p_new[3])
            or rho_new < self.model.min_range_m
        ):
            return x, p, False, d2
        return (rho_new, eta_new), p_new, True, d2

    def initial_state(
        self, measurements: list[BearingMeasurement]
    ) -> tuple[FloatArray, FloatArray]:
        """(x0, P0) from one measurement per object (the first detections; an edge bearing
        is refused, ValueError: it does not say where the centre is without a range).

        Bearing from the measurement; range from the foot's depression when given, rho =
        H / tan(delta) + R, else from the angular size when the radius is known (variances by
        first-order propagation), else the prior initial_range_m +- std. The foot comes first:
        it does not depend on the patch's width, which two merged posts make too wide.
        """
        by_index = {m.object_index: m for m in measurements}
        if any(m.edge_sign != 0 for m in measurements):
            raise ValueError("an edge bearing cannot start a filter (no range to place the "
                             "centre from)")
        if sorted(by_index) != list(range(self.model.n_objects)):
            raise ValueError(f"need one measurement for each of {self.model.n_objects} objects")
        x0 = np.zeros(self.model.dim_x)
        p0 = np.zeros((self.model.dim_x, self.model.dim_x))
        radius = self.model.object_radius_m
        for i, m in by_index.items():
            rho, rho_var = self.noise.initial_range_m, self.noise.initial_range_std_m**2
            if m.base_depression_rad is not None:
                dep = m.base_depression_rad
                rho = m.camera_height_m / math.tan(dep) + (radius or 0.0)
                d_rho = m.camera_height_m / math.sin(dep) ** 2
                rho_var = (d_rho * m.base_depression_std_rad) ** 2 + 1.0
            elif m.size_rad is not None and radius is not None:
                rho = range_from_angular_size(radius, m.size_rad)
                d_rho = radius * math.cos(m.size_rad / 2) / (2 * math.sin(m.size_rad / 2) ** 2)
                rho_var = (d_rho * m.size_std_rad) ** 2 + 1.0
            x0[2 * i] = max(rho, 2.0 * self.model.min_range_m)
            x0[2 * i + 1] = m.bearing_rad
            p0[2 * i, 2 * i] = rho_var
            p0[2 * i + 1, 2 * i + 1] = m.bearing_std_rad**2
        return x0, p0
