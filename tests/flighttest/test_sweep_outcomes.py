"""The sweep's flights are deterministic in their seeds, to the last bit.

The figures were first recorded at commit 0d1dc4c, before the hot paths of issue 19 (the
6-DOF state cache, the vectorised obstacle distances, the direct ENCAPSULATED_DATA packer, ...)
were rewritten, and every rewrite gave the same numbers. They were recorded again after the
autopilot of issue 20 (stall prevention, turn anticipation) and the avoidance changes of issue
16 (threats along the mission legs, border-clipped posts, fragment merging), which change the
flights on purpose, again when the SITL began to send a HEARTBEAT on every mode change as
ArduPlane does (the daemon sees GUIDED and the hand-back confirmed within a control step,
not at the next 1 Hz beat, so its mode manager moves on sooner), and again after the second
round of issue 16 (one take-command a post; tracks propagated on the GPS ground velocity),
and again when the single-obstacle law began to hold its edge from the ground course instead
of the nose (session 7: in a crosswind the crab angle had added to eta_d), and again when the
tracker began to range a post by its foot's depression below the horizontal (session 9: range
RMSE 5.3 -> 3.8 m and 6.4 -> 2.6 m; run 0 moved again by 6 cm when a foot began to join a track only
within 4 sigma of its predicted depression), and run 1 again when single_obstacles began to
take command 4 s out at its 26.4 m/s (session 11, `ttc_s` 4: the post taken on earlier,
passed at 12.58 m against 13.06), and run 0 again when a post lost at the coast timeout
while the mission's way back still ran into it began to be held off that way (session 13:
wings level past it instead of the mission's turn back, 11.79 m against 11.95, the estimates
unchanged).
A change that moves them must say why in its commit.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from flighttest.scenario import load_flight_scenario as load_scenario
from flighttest.sweep import SweepOptions, randomised_scenario, run_one

ROOT = Path(__file__).resolve().parents[2]
SINGLE = ROOT / "examples" / "single_obstacles.toml"

RECORDED_20S = {
    0: {"collided": False, "min_clearance_m": 11.792043766581848, "waypoints_reached": 0,
        "avoidance_events": 1, "range_rmse_m": 3.840588152037087,
        "bearing_rmse_rad": 0.009264669406616945},
    1: {"collided": False, "min_clearance_m": 12.581631159505289, "waypoints_reached": 1,
        "avoidance_events": 1, "range_rmse_m": 2.476660535298095,
        "bearing_rmse_rad": 0.0035504433101650494},
}


@pytest.mark.parametrize("index", sorted(RECORDED_20S))
def test_fixed_seed_sweep_run_flies_exactly_as_recorded(
        index: int) -> None:
    scenario = randomised_scenario(load_scenario(SINGLE), index, SweepOptions(runs=2))
    result = run_one((scenario, SweepOptions(duration_s=20.0), None))
    assert "error" not in result
    assert {k: result[k] for k in RECORDED_20S[index]} == RECORDED_20S[index]
