"""The sweep's flights are deterministic in their seeds, and the speed work did not move them.

The expected figures were recorded with `flighttest.sweep.run_one` at commit 0d1dc4c, before the
hot paths of issue 19 (the 6-DOF state cache, the vectorised obstacle distances, the
direct ENCAPSULATED_DATA packer, ...) were rewritten: every one of those rewrites must give
the same numbers to the last bit, so the comparison is exact.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from flighttest.scenario import load_flight_scenario as load_scenario
from flighttest.sweep import SweepOptions, randomised_scenario, run_one

ROOT = Path(__file__).resolve().parents[2]
SINGLE = ROOT / "examples" / "single_obstacles.toml"

RECORDED_20S = {
    0: {"collided": False, "min_clearance_m": 17.678030310367838, "waypoints_reached": 0,
        "avoidance_events": 1, "range_rmse_m": 3.2675918593678093,
        "bearing_rmse_rad": 0.011731385884429613},
    1: {"collided": False, "min_clearance_m": 15.517475395941421, "waypoints_reached": 0,
        "avoidance_events": 1, "range_rmse_m": 1.4205234100801538,
        "bearing_rmse_rad": 0.028269658250191315},
}


@pytest.mark.parametrize("index", sorted(RECORDED_20S))
def test_fixed_seed_sweep_run_flies_exactly_as_recorded_before_the_speed_work(
        index: int) -> None:
    scenario = randomised_scenario(load_scenario(SINGLE), index, SweepOptions(runs=2))
    result = run_one((scenario, SweepOptions(duration_s=20.0), None))
    assert "error" not in result
    assert {k: result[k] for k in RECORDED_20S[index]} == RECORDED_20S[index]
