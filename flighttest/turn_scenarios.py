"""The SITL scenarios of the turn-anticipation flights (bench/turn_anticipation.py and
tests/sitl/test_turn_anticipation.py): a single corner, and a regular polygon flown in a loop,
for the 6-DOF aircraft at 100 m in a steady wind with light gusts. Each function returns the
scenario's TOML text (`sitl.scenario.parse_scenario` reads it)."""

from __future__ import annotations

import math


def _scenario(name: str, seed: int, airspeed_mps: float, start: str, wind_mps: float,
              wind_from_deg: float, rest: str) -> str:
    """The TOML both scenarios share: the 6-DOF at `airspeed_mps` and 100 m from `start`
    (its position lines), the wind with light gusts, then `rest` (mission and waypoints)."""
    return f"""
name = "{name}"
duration_s = 600
seed = {seed}
[aircraft]
model = "6dof"
airspeed_mps = {airspeed_mps}
altitude_m = 100.0
{start}
[wind]
speed_mps = {wind_mps}
from_deg = {wind_from_deg}
gusts = "light"
{rest}"""


def corner_scenario(turn_deg: float, airspeed_mps: float, wind_mps: float, wind_from_deg: float,
                    seed: int, pass_by_m: float = 0.0, leg_m: float = 500.0,
                    lead_in_m: float = 100.0) -> str:
    """Two legs of `leg_m` meeting at the origin with a change of direction of `turn_deg` (to
    the right), flown from a start `lead_in_m` before the first leg; the corner's waypoint
    has `pass_by_m` (NAV_WAYPOINT param3: > 0 flies through it); the mission ends in a
    loiter."""
    out = math.radians(turn_deg)
    return _scenario("corner", seed, airspeed_mps, f"north_m = {-leg_m - lead_in_m}", wind_mps,
                     wind_from_deg, f"""[mission]
end_action = "loiter"
[[waypoints]]
north_m = {-leg_m}
east_m = 0.0
altitude_m = 100.0
[[waypoints]]
north_m = 0.0
east_m = 0.0
altitude_m = 100.0
pass_by_m = {pass_by_m}
[[waypoints]]
north_m = {leg_m * math.cos(out):.3f}
east_m = {leg_m * math.sin(out):.3f}
altitude_m = 100.0
""")


def polygon_scenario(sides: int, radius_m: float, airspeed_mps: float, wind_mps: float,
                     wind_from_deg: float, seed: int, pass_by_m: float = 0.0) -> str:
    """A regular polygon of `sides` vertices on a circle of `radius_m` about the origin, flown
    clockwise in a loop, every vertex with `pass_by_m` (NAV_WAYPOINT param3); the aircraft
    starts on its last vertex heading for the first."""
    points = [(radius_m * math.cos(2 * math.pi * k / sides),
               radius_m * math.sin(2 * math.pi * k / sides)) for k in range(sides)]
    start_n, start_e = points[-1]
    heading = math.degrees(math.atan2(points[0][1] - start_e, points[0][0] - start_n))
    waypoints = "".join(
        f"\n[[waypoints]]\nnorth_m = {n:.3f}\neast_m = {e:.3f}\naltitude_m = 100.0\n"
        f"pass_by_m = {pass_by_m}\n" for n, e in points)
    return _scenario("polygon", seed, airspeed_mps,
                     f"north_m = {start_n:.3f}\neast_m = {start_e:.3f}\n"
                     f"heading_deg = {heading:.3f}", wind_mps, wind_from_deg, waypoints + "\n")
