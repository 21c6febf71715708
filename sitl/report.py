"""The report folder of a SITL run: report.json (figures) and ground_track.png (the flown
track over the mission), both made from the Simulation's counters and the truth log.

report.json keys: scenario, model, seed, ended_by ("duration", "sigint", "sigterm"), duration_s
(simulated seconds flown), planned_duration_s, wall_time_s, real_time_factor (simulated / wall
seconds), speedup, waypoints_reached, waypoint_passes (time_s, index, distance_m),
closest_approach_m (per mission item, null for DO_JUMP), max_cross_track_m (distance to the
nearest mission leg in AUTO, from the first waypoint on), mode_changes (time_s, from, to,
reason), final_mode, landing (a NAV_LAND's touchdown_time_s, touchdown_sink_mps,
touchdown_distance_m / _along_m / _cross_m from the landing point, stop_time_s,
stop_distance_m, disarm_time_s; null without one), truth_log, then whatever the attachments put in
`Simulation.report_extras`: the MAVLink layer's mavlink_* counters; the sensor streams'
collided, collision_time_s, min_clearance_m, frames_sent, frames_dropped, laser_samples,
laser_returns, cameras (per camera), video_link (sitl/sensor_streams.py). ended_by is then also
"collision" when the aircraft hit something.

Images in `Simulation.report_images` (the camera snapshots at 25 / 50 / 75 % of the
duration) are written as <name>.png; the ground track shows the scenario's obstacles and
city (footprints) and the targets' start points.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.patches import Circle, Polygon

from sitl.mission import DoJump
from sitl.scenario import Scenario
from sitl.simulation import Simulation
from sitl.truth_log import read_truth_log
from sitl.world import COLOR_RGB, Cylinder, World
from wireformat.report_json import finite_or_none, report_json

REPORT_FILE = "report.json"
GROUND_TRACK_FILE = "ground_track.png"
TRUTH_LOG_FILE = "truth.csv"


def waypoint_passes(sim: Simulation) -> list[dict[str, Any]]:
    """The mission items reached so far, in order: time_s, index and distance_m (None for a
    DO_JUMP)."""
    return [{"time_s": p.time_s, "index": p.index, "distance_m": finite_or_none(p.distance_m)}
            for p in sim.passes]


def build_report(sim: Simulation, scenario: Scenario, wall_time_s: float, ended_by: str,
                 speedup: float) -> dict[str, Any]:
    """The figures of a run, as a JSON-ready dict."""
    return {
        "scenario": scenario.name,
        "model": scenario.aircraft.model,
        "seed": scenario.seed,
        "ended_by": ended_by,
        "duration_s": sim.time_s,
        "planned_duration_s": scenario.duration_s,
        "wall_time_s": wall_time_s,
        "real_time_factor": sim.time_s / wall_time_s if wall_time_s > 0.0 else None,
        "speedup": speedup,
        "waypoints_reached": sim.waypoints_reached,
        "waypoint_passes": waypoint_passes(sim),
        "closest_approach_m": [finite_or_none(d) for d in sim.closest_approach_m()],
        "max_cross_track_m": sim.max_cross_track_m,
        "mode_changes": [
            {"time_s": c.time_s, "from": c.old.name, "to": c.new.name, "reason": c.reason}
            for c in sim.mode_changes
        ],
        "final_mode": sim.mode.name,
        "landing": (None if sim.landing_record is None else
                    {k: finite_or_none(v) for k, v in sim.landing_record.items()}),
        "truth_log": TRUTH_LOG_FILE,
        **sim.report_extras,
    }


def _draw_world(ax: Any, world: World) -> None:
    """Obstacle footprints (filled in their colour) and target start points, east-north."""
    for index, obstacle in enumerate(world.obstacles):
        rgb = tuple(c / 255.0 for c in COLOR_RGB[obstacle.color])
        label = "obstacles" if index == 0 else None
        if isinstance(obstacle, Cylinder):
            patch: Any = Circle((obstacle.east_m, obstacle.north_m), obstacle.radius_m)
        else:
            corners = obstacle.corners_ne()
            patch = Polygon(corners[:, ::-1], closed=True)
        patch.set(facecolor=rgb, edgecolor="k", lw=0.5, alpha=0.6, label=label, zorder=1)
        ax.add_patch(patch)
    if world.targets:
        start = world.target_positions_ne(0.0)
        ax.scatter(start[:, 1], start[:, 0], marker="x", color="tab:purple", zorder=3,
                   label="targets (t = 0)")


def plot_ground_track(truth_log_path: Path, sim: Simulation, title: str, out_path: Path,
                      world: World | None = None) -> None:
    """East-north plot of the flown track with the mission's items, home and the world."""
    log = read_truth_log(truth_log_path)
    fig, ax = plt.subplots(figsize=(7, 7))
    try:
        if world is not None:
            _draw_world(ax, world)
        if len(log):
            ax.plot(log["east_m"], log["north_m"], lw=1.0, color="tab:blue", label="flown")
        nav = [item for item in sim.mission.items if not isinstance(item, DoJump)]
        if nav:
            east = [item.east_m for item in nav]
            north = [item.north_m for item in nav]
            if sim.mission.end_action == "loop":
                east, north = [*east, east[0]], [*north, north[0]]
            ax.plot(east, north, "--", color="tab:gray", lw=1.0, label="mission")
            ax.scatter([item.east_m for item in nav], [item.north_m for item in nav],
                       marker="s", color="tab:red", zorder=3, label="items")
            for index, item in enumerate(sim.mission.items):
                if not isinstance(item, DoJump):
                    ax.annotate(str(index), (item.east_m, item.north_m),
                                textcoords="offset points", xytext=(4, 4))
        ax.scatter([sim.home.east_m], [sim.home.north_m], marker="^", color="k", label="home")
        ax.set_xlabel("east (m)")
        ax.set_ylabel("north (m)")
        ax.set_title(title)
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best")
        fig.savefig(out_path, dpi=100)
    finally:
        plt.close(fig)


def write_report(report_dir: Path, sim: Simulation, scenario: Scenario, wall_time_s: float,
                 ended_by: str, speedup: float) -> dict[str, Any]:
    """Write report.json and ground_track.png into `report_dir` (the truth log is already
    there); returns the report dict."""
    report_dir.mkdir(parents=True, exist_ok=True)
    report = build_report(sim, scenario, wall_time_s, ended_by, speedup)
    (report_dir / REPORT_FILE).write_text(report_json(report), encoding="utf-8")
    truth = report_dir / TRUTH_LOG_FILE
    if truth.exists():
        plot_ground_track(truth, sim, f"{scenario.name} ({scenario.aircraft.model})",
                          report_dir / GROUND_TRACK_FILE, scenario.world())
    for name, image in sim.report_images.items():
        if not cv2.imwrite(str(report_dir / f"{name}.png"), image):
            raise ValueError(f"could not write the report image {name}.png")
    return report
