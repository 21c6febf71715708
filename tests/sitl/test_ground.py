"""The ground start (`sitl.ground`): held on the runway, lift-off when lift exceeds weight,
the ground roll's physics against its closed form."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sitl.aircraft import StabilisedCommand
from sitl.airframe import Airframe
from sitl.ground import MAX_ROTATION_RAD, ground_forces_n, liftoff_speed_mps
from sitl.modes import FlightMode
from sitl.scenario import parse_scenario
from sitl.simulation import Simulation
from tests.sitl.mavlink_harness import scenario_text


def ground_sim(model: str) -> Simulation:
    return Simulation.from_scenario(parse_scenario(scenario_text(model, start="ground")))


def test_lift_equals_weight_at_the_liftoff_speed() -> None:
    af = Airframe.aerosonde()
    v = liftoff_speed_mps(af)
    _, lift = ground_forces_n(af, v, MAX_ROTATION_RAD, 1.0)
    assert lift == pytest.approx(af.mass_kg * af.gravity_mps2, rel=1e-12)
    # The Aerosonde rotated to 12 deg: C_L = 0.28 + 3.45 * 0.2094 = 1.002, V = 19.46 m/s.
    assert v == pytest.approx(19.46, abs=0.01)


@pytest.mark.parametrize("model", ["kinematic", "6dof"])
def test_disarmed_aircraft_stays_on_the_runway_in_manual(model: str) -> None:
    sim = ground_sim(model)
    assert sim.mode == FlightMode.MANUAL and not sim.armed and sim.on_ground
    sim.set_mode("TAKEOFF")
    sim.run_until(10.0)
    assert sim.on_ground
    assert (sim.position.north_m, sim.position.altitude_m) == (0.0, 0.0)
    assert float(sim.state.throttle[0]) == 0.0


@pytest.mark.parametrize("model", ["kinematic", "6dof"])
def test_armed_takeoff_rolls_lifts_off_and_climbs_to_tkoff_alt(model: str) -> None:
    sim = ground_sim(model)
    sim.set_armed(True)
    sim.set_mode("TAKEOFF")
    rolled: list[float] = []
    sim.add_step_hook(lambda t, s: rolled.append(float(s.airspeed_mps[0]))
                      if sim.on_ground else None)
    sim.run_until(60.0)
    assert not sim.on_ground
    # Lift-off at the speed where lift at the rotation angle reaches the weight.
    assert max(rolled) == pytest.approx(liftoff_speed_mps(Airframe.aerosonde()), abs=1.5)
    assert sim.mode == FlightMode.TAKEOFF
    assert sim.position.altitude_m == pytest.approx(sim.params["TKOFF_ALT"], abs=3.0)


def test_a_ground_roll_without_throttle_decelerates_to_rest() -> None:
    sim = ground_sim("kinematic")
    body = sim.aircraft
    body.speed_mps = 10.0  # type: ignore[attr-defined]
    cmd = StabilisedCommand(np.array([0.0]), np.array([0.0]), np.array([0.0]))
    for _ in range(500):
        body.step(cmd, np.zeros((1, 3)), 0.02)
    assert body.speed_mps == 0.0  # type: ignore[attr-defined]
    assert math.isfinite(float(body.state.north_m[0]))
