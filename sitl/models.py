"""Building a scenario's aircraft model and wind source (the edge where degrees and
meteorological wind directions become radians and blowing-TO vectors)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from sitl.aircraft import AircraftBatch, KinematicState
from sitl.airframe import Airframe
from sitl.ground import GroundStartAircraft
from sitl.inner_loops import InnerLoopDesign
from sitl.kinematic import KinematicBatch, KinematicParams
from sitl.parameters import PARAMETER_SPECS
from sitl.scenario import AircraftConfig, Scenario, WindConfig
from sitl.sixdof import SixDofBatch
from sitl.wind import GustModel, wind_ned_from_meteo
from sitl.wind_sources import SteadyWind, WindSource
from vision.frames import FloatArray, rotation_ned_from_body_batch

_SPEC = {spec.name: spec for spec in PARAMETER_SPECS}


def build_aircraft(config: AircraftConfig, wind: WindConfig | None = None,
                   seed: int = 0) -> AircraftBatch:
    """One aircraft of the configured model, airborne and wings level at the start state.

    The models' own attitude and airspeed limits are set to the widest values the
    parameter table allows, so that ROLL_LIMIT_DEG, the pitch limits and the airspeed
    limits -- applied by the autopilot -- are what bound the aircraft. The 6-DOF model
    starts trimmed in the steady wind and integrates the Dryden gusts itself (in body
    axes, at its physics substep), seeded with the scenario's seed.
    """
    heading_rad = math.radians(config.heading_deg)
    if config.start == "ground":
        def airborne(north_m: float, east_m: float, altitude_m: float, yaw_rad: float,
                     airspeed_mps: float) -> AircraftBatch:
            return build_aircraft(dataclasses.replace(
                config, start="air", north_m=north_m, east_m=east_m, altitude_m=altitude_m,
                heading_deg=math.degrees(yaw_rad), airspeed_mps=airspeed_mps), wind, seed)
        return GroundStartAircraft(airborne, Airframe.aerosonde(), config.north_m,
                                   config.east_m, heading_rad)
    roll_max_rad = math.radians(_SPEC["ROLL_LIMIT_DEG"].maximum)
    pitch_max_rad = math.radians(max(_SPEC["PTCH_LIM_MAX_DEG"].maximum,
                                     -_SPEC["PTCH_LIM_MIN_DEG"].minimum))
    if config.model == "kinematic":
        params = KinematicParams(
            roll_limit_rad=roll_max_rad,
            pitch_limit_rad=pitch_max_rad,
            airspeed_min_mps=_SPEC["AIRSPEED_MIN"].minimum,
            airspeed_max_mps=_SPEC["AIRSPEED_MAX"].maximum,
        )
        return KinematicBatch(1, north_m=config.north_m, east_m=config.east_m,
                              altitude_m=config.altitude_m, yaw_rad=heading_rad,
                              airspeed_mps=config.airspeed_mps, params=params)
    w = wind if wind is not None else WindConfig()
    steady = wind_ned_from_meteo(w.speed_mps, math.radians(w.from_deg))
    gusts = (None if w.gusts == "none" else
             GustModel.from_intensity(w.gusts, 1, config.airspeed_mps, seed))
    return SixDofBatch(1, north_m=config.north_m, east_m=config.east_m,
                       altitude_m=config.altitude_m, yaw_rad=heading_rad,
                       airspeed_mps=config.airspeed_mps, initial_wind_ned_mps=steady,
                       gusts=gusts,
                       design=InnerLoopDesign(roll_limit_rad=roll_max_rad,
                                              pitch_limit_rad=pitch_max_rad))


def build_aircraft_and_wind(scenario: Scenario) -> tuple[AircraftBatch, WindSource]:
    """The scenario's aircraft and the wind source that goes with it (see `build_wind`)."""
    return (build_aircraft(scenario.aircraft, scenario.wind, scenario.seed),
            build_wind(scenario))


class MeteoWind:
    """Steady wind plus Dryden gusts for the kinematic model (body-axis gusts rotated to NED
    by the aircraft's attitude).

    The gust filters advance by the time elapsed since the previous call, so a Simulation
    that asks once per control period gets one filter step per period.
    """

    def __init__(self, config: WindConfig, seed: int, nominal_airspeed_mps: float) -> None:
        self.steady_ned_mps = wind_ned_from_meteo(config.speed_mps, math.radians(config.from_deg))
        self.gusts = (None if config.gusts == "none" else
                      GustModel.from_intensity(config.gusts, 1, nominal_airspeed_mps, seed))
        self._last_time_s: float | None = None

    def wind_ned_mps(self, time_s: float, state: KinematicState) -> FloatArray:
        n = state.north_m.shape[0]
        steady = np.tile(self.steady_ned_mps, (n, 1))
        if self.gusts is None or self.gusts.n != n:
            return steady
        if self._last_time_s is not None and time_s > self._last_time_s:
            body = self.gusts.step(time_s - self._last_time_s)
        else:
            body = self.gusts.current()
        self._last_time_s = time_s
        rotation = rotation_ned_from_body_batch(state.roll_rad, state.pitch_rad, state.yaw_rad)
        gust_ned: FloatArray = np.einsum("nij,nj->ni", rotation, body)
        return steady + gust_ned


def build_wind(scenario: Scenario) -> WindSource:
    """The wind source of a scenario: steady wind plus gusts for the kinematic model; the
    steady wind alone for the 6-DOF model, which integrates its gusts itself."""
    w = scenario.wind
    if scenario.aircraft.model == "6dof":
        steady = wind_ned_from_meteo(w.speed_mps, math.radians(w.from_deg))
        return SteadyWind(float(steady[0]), float(steady[1]), float(steady[2]))
    return MeteoWind(w, scenario.seed, scenario.aircraft.airspeed_mps)
