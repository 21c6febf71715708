"""One laser-behaviour flight in one process: the SITL `Simulation`, a forward laser, and a
ground-station behaviour that plans waypoint missions (gcs/behaviours/laser_avoidance.py).

What runs, in sim time (no sockets, no subprocesses, so a sweep of flights fits on two cores):

    Simulation (the scenario's model, mission and world)
      -> sitl.laser.LaserRangefinder on the true pose (and the true velocity, which a
         gimballed mount points along)
      -> the DISTANCE_SENSOR the vehicle sends (sitl.sensor_streams), packed and parsed as
         MAVLink 2 bytes (cm ranges, the float32 quaternion)
      -> the daemon's DistanceObservation of it (gcs.behaviours.interface), with the
         telemetry the vehicle would send (GLOBAL_POSITION_INT, ATTITUDE and VFR_HUD of
         this step) -> behaviour.observe_distance
      -> behaviour.take_mission -> converted with the vehicle's own wire conversion
         (sitl.mavlink_mission) and applied `upload_delay_s + upload_s_per_item * items`
         later -> behaviour.mission_result.

It stands in for the mission protocol of `gcs fly`, whose MAVLink bytes the `gcs fly` tests
exercise, with the daemon's semantics: one upload at a time, and when it ends the newest plan
queued meanwhile is the next one (`take_mission` is polled only while no upload is in
flight). With `serial_uploads=False` every plan is instead taken at once and applied its own
delay later, in order, as bench/laser_sweep.py does: no plan is dropped, so a plan that
overrides another one always lands. The delay stands for what `gcs fly` measures: planning,
one round trip per item, the ACK. At speedup 2.5, rrt_city's 7-22 item plans took 2-4 s of
sim time, roughly 0.5 s + 0.15 s per item.

Truth: collided (sphere of half the wing span against every obstacle, not the ground), the
least clearance from that sphere on the world's exact geometry, and which obstacles the beam
returned from.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from flighttest.scenario import FlightScenario as Scenario
from gcs.behaviours.interface import DistanceObservation, distance_observation
from gcs.link import MissionItemInt
from gcs.vehicle_state import AirDataSample, AttitudeSample, PositionSample, Telemetry
from sitl.laser import LaserRangefinder, LaserReading, LaserSpec, distance_sensor_fields
from sitl.mavlink_mission import item_from_wire, wire_from_item
from sitl.mavlink_vehicle import DEFAULT_ORIGIN
from sitl.mission import Mission
from sitl.sensor_streams import distance_sensor_message, half_span_m
from sitl.simulation import Simulation
from vision.geodesy import geodetic_from_ned


class MissionPlanningBehaviour(Protocol):
    """What the loop needs of a laser behaviour (`LaserMissionBehaviour` has it)."""

    def mission_downloaded(self, items: list[MissionItemInt]) -> None: ...

    def observe_distance(self, obs: DistanceObservation) -> None: ...

    def take_mission(self) -> list[MissionItemInt] | None: ...

    def mission_result(self, error: str | None) -> None: ...


@dataclass(frozen=True)
class LaserFlight:
    """The truth of one flight: collision, least clearance, how long it flew, the track
    (time, north, east, down) every `track_every` control steps, the obstacle hit (index into
    the world's obstacles, None without a collision) and the obstacles the beam returned from
    (in range) before the flight ended."""

    collided: bool
    min_clearance_m: float
    flown_s: float
    track: np.ndarray
    hit_obstacle: int | None
    seen_obstacles: frozenset[int]

    @property
    def hit_unseen(self) -> bool:
        """A collision with an obstacle the beam never returned from: the sensor's blind
        spot (an obstacle beside the beam line, within the airframe's reach of it), which no
        planner fed by the laser alone can answer."""
        return self.hit_obstacle is not None and self.hit_obstacle not in self.seen_obstacles


def home_item(sim: Simulation) -> MissionItemInt:
    """Mission item 0 (home) as the vehicle reports it."""
    lat, lon, _ = geodetic_from_ned(DEFAULT_ORIGIN, sim.home.north_m, sim.home.east_m, 0.0)
    return MissionItemInt(16, x=round(math.degrees(lat) * 1e7), y=round(math.degrees(lon) * 1e7),
                          z=DEFAULT_ORIGIN.alt_m)


def telemetry(sim: Simulation) -> Telemetry:
    """GLOBAL_POSITION_INT, ATTITUDE and VFR_HUD of aircraft 0 at this step, as the pipeline
    keeps them."""
    s = sim.state
    t_ms = sim.time_boot_ms
    lat, lon, alt = geodetic_from_ned(DEFAULT_ORIGIN, float(s.north_m[0]), float(s.east_m[0]),
                                      float(s.down_m[0]))
    v = s.velocity_ned_mps[0]
    pos = PositionSample(t_ms, math.degrees(lat), math.degrees(lon), alt, -float(s.down_m[0]),
                         (float(v[0]), float(v[1]), float(v[2])), float(s.yaw_rad[0]))
    att = AttitudeSample(t_ms, float(s.roll_rad[0]), float(s.pitch_rad[0]), float(s.yaw_rad[0]),
                         0.0, 0.0, 0.0)
    air = AirDataSample(t_ms, float(s.airspeed_mps[0]), math.hypot(float(v[0]), float(v[1])),
                        -float(v[2]), 0, -float(s.down_m[0]))
    return Telemetry(1, t_ms, attitude=att, position=pos, air_data=air)


def wire_bytes(wire: mavlink2.MAVLink, reading: LaserReading, spec: LaserSpec,
               time_boot_ms: int) -> bytearray:
    """The MAVLink 2 bytes of the DISTANCE_SENSOR the vehicle sends for `reading`."""
    msg = distance_sensor_message(distance_sensor_fields(reading, spec), time_boot_ms,
                                  spec.noise_m, quaternion=reading.quaternion)
    return bytearray(msg.pack(wire))


def fly_laser_behaviour(scenario: Scenario, behaviour: MissionPlanningBehaviour,
                        upload_delay_s: float = 1.0, duration_s: float | None = None,
                        track_every: int = 10, upload_s_per_item: float = 0.0,
                        serial_uploads: bool = True, dropout: float = 0.0) -> LaserFlight:
    """Fly `scenario` (it needs a [laser]) with `behaviour` planning its missions (module doc);
    the flight ends at `duration_s` (default the scenario's) or at the first collision.
    `dropout` is the probability that a reading is lost on the link before the ground station
    sees it (independent per reading, drawn from the scenario's seed)."""
    if scenario.laser is None:
        raise ValueError(f"scenario {scenario.name!r} has no [laser]")
    for name, value in (("upload_delay_s", upload_delay_s),
                        ("upload_s_per_item", upload_s_per_item)):
        if not (math.isfinite(value) and value >= 0.0):
            raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
    if not 0.0 <= dropout < 1.0:
        raise ValueError(f"dropout must be in [0, 1), got {dropout!r}")
    if track_every < 1:
        raise ValueError(f"track_every must be >= 1, got {track_every!r}")
    sim = Simulation.from_scenario(scenario)
    world = scenario.world()
    spec = scenario.laser.to_spec()
    laser = LaserRangefinder(world, spec, seed=scenario.seed)
    radius = half_span_m(sim)
    lost = np.random.default_rng([scenario.seed, 0x10557])
    wire = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    behaviour.mission_downloaded(
        [home_item(sim), *(wire_from_item(i, DEFAULT_ORIGIN)
                           for i in sim.mission.items)])
    in_flight: list[tuple[float, list[MissionItemInt]]] = []
    collided = False
    hit: int | None = None
    seen: set[int] = set()
    min_clearance = math.inf
    track: list[tuple[float, float, float, float]] = []
    steps = round((scenario.duration_s if duration_s is None else duration_s)
                  / sim.control_period_s)
    for k in range(steps):
        sim.step()
        s = sim.state
        t = sim.time_s
        pos = np.array([float(s.north_m[0]), float(s.east_m[0]), float(s.down_m[0])])
        if k % track_every == 0:
            track.append((t, float(pos[0]), float(pos[1]), float(pos[2])))
        min_clearance = min(min_clearance, float(world.clearance_m(pos[None, :])[0]) - radius)
        if world.collides(pos, radius, include_ground=False):
            collided = True
            hit = int(np.argmin(world.obstacle_distances_m(pos[None, :])[0]))
            break
        reading = laser.step(t, pos, float(s.roll_rad[0]), float(s.pitch_rad[0]),
                             float(s.yaw_rad[0]), s.velocity_ned_mps[0])
        if reading is not None and not (dropout and lost.random() < dropout):
            if reading.range_m is not None and reading.hit_index >= 0:
                seen.add(reading.hit_index)
            behaviour.observe_distance(distance_observation(
                wire.decode(wire_bytes(wire, reading, spec, sim.time_boot_ms)), telemetry(sim)))
        while in_flight and in_flight[0][0] <= t:
            _, items = in_flight.pop(0)
            sim.set_mission(Mission(tuple(item_from_wire(i, DEFAULT_ORIGIN)
                                          for i in items[1:]), sim.mission.end_action))
            behaviour.mission_result(None)
        if not (serial_uploads and in_flight):
            plan = behaviour.take_mission()
            if plan is not None:
                in_flight.append((t + upload_delay_s + upload_s_per_item * len(plan), plan))
    return LaserFlight(collided, min_clearance, sim.time_s, np.array(track), hit,
                      frozenset(seen))


__all__ = ["LaserFlight", "MissionPlanningBehaviour", "fly_laser_behaviour", "home_item",
           "telemetry", "wire_bytes"]
