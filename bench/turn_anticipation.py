"""Turn anticipation in wind: the 6-DOF Aerosonde flies single corners of 30..150 deg and a
pentagon, with ArduPlane's turn distance and with pass-through waypoints (pass_by_m), in a
steady wind with light gusts, and prints the largest distance from the mission's legs.

    python bench/turn_anticipation.py [--json] [--wind 6] [--airspeed 20] [--seeds 3]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from flighttest.turn_scenarios import corner_scenario, polygon_scenario
from sitl.scenario import parse_scenario
from sitl.simulation import Simulation


def fly_corner(turn_deg: float, airspeed_mps: float, wind_mps: float, wind_from_deg: float,
               seed: int, pass_by_m: float = 0.0) -> dict[str, float]:
    """max_cross_track_m of one corner flight, until the last waypoint is reached."""
    sim = Simulation.from_scenario(parse_scenario(corner_scenario(
        turn_deg, airspeed_mps, wind_mps, wind_from_deg, seed, pass_by_m)))
    sim.run_until(200.0, should_stop=lambda: sim.navigator.mission_finished)
    return {"turn_deg": turn_deg, "max_cross_track_m": sim.max_cross_track_m,
            "waypoints_reached": float(sim.waypoints_reached)}


def fly_polygon(sides: int, radius_m: float, airspeed_mps: float, wind_mps: float,
                wind_from_deg: float, seed: int, duration_s: float) -> dict[str, float]:
    sim = Simulation.from_scenario(parse_scenario(polygon_scenario(
        sides, radius_m, airspeed_mps, wind_mps, wind_from_deg, seed)))
    sim.run_until(duration_s)
    return {"max_cross_track_m": sim.max_cross_track_m,
            "waypoints_reached": float(sim.waypoints_reached)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--wind", type=float, default=6.0)
    parser.add_argument("--airspeed", type=float, default=20.0)
    parser.add_argument("--seeds", type=int, default=3)
    args = parser.parse_args(argv)
    figures: dict[str, object] = {"airspeed_mps": args.airspeed, "wind_mps": args.wind}
    corners = {}
    for turn in (30.0, 60.0, 90.0, 120.0, 150.0):
        worst = {"anticipated": 0.0, "pass_through": 0.0}
        for seed in range(args.seeds):
            for k, wind_from in enumerate((0.0, 90.0, 180.0, 270.0)):
                s = seed * 4 + k
                worst["anticipated"] = max(worst["anticipated"], fly_corner(
                    turn, args.airspeed, args.wind, wind_from, s)["max_cross_track_m"])
                worst["pass_through"] = max(worst["pass_through"], fly_corner(
                    turn, args.airspeed, args.wind, wind_from, s, 1.0)["max_cross_track_m"])
        corners[f"{turn:g}"] = worst
        if not args.json:
            print(f"corner {turn:5.0f} deg: max cross-track {worst['anticipated']:6.1f} m "
                  f"anticipated, {worst['pass_through']:6.1f} m flown through")
    figures["corner_max_cross_track_m"] = corners
    pentagon = max(fly_polygon(5, 300.0, args.airspeed, args.wind, wind_from, seed, 250.0)
                   ["max_cross_track_m"] for seed in range(args.seeds)
                   for wind_from in (0.0, 45.0, 135.0, 250.0))
    figures["pentagon_max_cross_track_m"] = pentagon
    if not args.json:
        print(f"pentagon (r 300 m): max cross-track {pentagon:.1f} m")
    print(json.dumps(figures))
    return 0


if __name__ == "__main__":
    sys.exit(main())
