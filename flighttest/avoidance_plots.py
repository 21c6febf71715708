"""Plots of an avoidance flight in the manner of the seed's figures (3.7-3.19).

`plot_ground_track`: east-north track with the obstacles drawn to scale, the waypoint path
and the stretches flown by the reactive tier highlighted (seed Fig 3.7, 3.18).
`plot_estimates`: estimated range and bearing of the obstacle being tracked against the
truth from the world and the flown state (seed Fig 3.8-3.13).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Circle, Polygon

from flighttest.estimate_truth import truth_for_estimates
from flighttest.scenario import FlightScenario as Scenario
from sitl.world import Box, Cylinder, World


def plot_ground_track(truth: dict[str, np.ndarray], scenario: Scenario, world: World,
                      report: dict[str, Any], out_path: Path) -> None:
    """Ground track, obstacles, waypoints; avoidance stretches in red."""
    fig, ax = plt.subplots(figsize=(7, 7))
    try:
        for ob in world.obstacles:
            if isinstance(ob, Cylinder):
                ax.add_patch(Circle((ob.east_m, ob.north_m), ob.radius_m, color="tab:red",
                                    alpha=0.6))
            elif isinstance(ob, Box):
                corners = ob.corners_ne()
                ax.add_patch(Polygon(np.column_stack([corners[:, 1], corners[:, 0]]),
                                     closed=True, color="tab:orange", alpha=0.4))
        wps = scenario.waypoints
        east = [w.east_m for w in wps] + [wps[0].east_m]
        north = [w.north_m for w in wps] + [wps[0].north_m]
        ax.plot(east, north, "--", color="tab:gray", lw=1.0, label="waypoint path")
        ax.scatter([w.east_m for w in wps], [w.north_m for w in wps], marker="s",
                   color="k", zorder=3, label="waypoints")
        t = truth["time_s"]
        ax.plot(truth["east_m"], truth["north_m"], color="tab:blue", lw=1.0, label="flown")
        first = True
        for ev in report.get("avoidance_events", []):
            sel = (t >= float(ev["start_s"])) & (t <= float(ev["end_s"]))
            ax.plot(truth["east_m"][sel], truth["north_m"][sel], color="tab:red", lw=2.0,
                    label="reactive tier in command" if first else None)
            first = False
        clearance = report.get("min_clearance_m")
        ax.set_title(f"{scenario.name}: min clearance "
                     f"{'-' if clearance is None else f'{clearance:.1f} m'}"
                     f"{', COLLIDED' if report.get('collided') else ''}")
        ax.set_xlabel("east (m)")
        ax.set_ylabel("north (m)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
        fig.savefig(out_path, dpi=100)
    finally:
        plt.close(fig)


def plot_estimates(estimates: np.ndarray, truth: dict[str, np.ndarray], world: World,
                   out_path: Path) -> None:
    """Range and bearing estimates against the truth of the obstacle they refer to."""
    _, _, true = truth_for_estimates(estimates, truth, world)
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    try:
        if estimates.size:
            ax1.plot(true[:, 0], true[:, 1], ".", ms=2, color="k", label="truth")
            ax1.plot(estimates[:, 0], estimates[:, 1], ".", ms=2, color="tab:blue",
                     label="OOSM-EKF")
            ax2.plot(true[:, 0], np.degrees(true[:, 2]), ".", ms=2, color="k", label="truth")
            ax2.plot(estimates[:, 0], np.degrees(estimates[:, 2]), ".", ms=2,
                     color="tab:blue", label="OOSM-EKF")
        ax1.set_ylabel("range to centre (m)")
        ax2.set_ylabel("bearing (deg)")
        ax2.set_xlabel("time (s)")
        for ax in (ax1, ax2):
            ax.grid(True, alpha=0.3)
            ax.legend(loc="best", fontsize=8)
        ax1.set_title("obstacle range and bearing: estimate vs truth")
        fig.savefig(out_path, dpi=100)
    finally:
        plt.close(fig)




def plot_altitude_profile(truth: dict[str, np.ndarray], world: World, out_path: Path) -> None:
    """Altitude against distance flown, with the height band of every box the track passes
    under or through (seed Fig 3.19: diving under an overpass)."""
    dist = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(truth["north_m"]),
                                                     np.diff(truth["east_m"])))])
    fig, ax = plt.subplots(figsize=(8, 4))
    try:
        ax.plot(dist, truth["altitude_m"], color="tab:blue", lw=1.0, label="flown altitude")
        for ob in world.obstacles:
            if not isinstance(ob, Box):
                continue
            mid = -(ob.base_m + 0.5 * ob.height_m) + world.ground.down_m
            pts = np.column_stack([truth["north_m"], truth["east_m"],
                                   np.full(dist.shape, mid)])
            inside = ob.signed_distance_m(pts, world.ground.down_m) <= 0.0
            if np.any(inside):
                ax.fill_between(dist, ob.base_m, ob.base_m + ob.height_m, where=inside,
                                color="tab:orange", alpha=0.5, label="overhead obstacle")
        ax.set_xlabel("distance flown (m)")
        ax.set_ylabel("altitude (m)")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
        fig.savefig(out_path, dpi=100)
    finally:
        plt.close(fig)


def write_truth_figures(report_dir: Path, scenario: Scenario, estimates: np.ndarray) -> None:
    """For a `gcs fly` report folder: range_rmse_m and bearing_rmse_rad (the behaviour's
    estimates against the SITL truth log and the scenario's world) added to report.json, and
    avoidance_track.png, estimates.png, altitude_profile.png. A folder without a truth log
    or report is left as it is."""
    import json

    from sitl.truth_log import read_truth_log
    from wireformat.report_json import report_json

    truth_path, report_path = report_dir / "truth.csv", report_dir / "report.json"
    if not truth_path.is_file() or not report_path.is_file():
        return
    log = read_truth_log(truth_path)
    truth = {k: np.asarray(log[k], dtype=float) for k in ("time_s", "north_m", "east_m",
                                                           "altitude_m", "yaw_rad")}
    world = scenario.world()
    range_rmse, bearing_rmse, _ = truth_for_estimates(estimates, truth, world)
    report = json.loads(report_path.read_text(encoding="utf-8"))
    report["range_rmse_m"] = range_rmse
    report["bearing_rmse_rad"] = bearing_rmse
    report_path.write_text(report_json(report), encoding="utf-8")
    plot_ground_track(truth, scenario, world, report, report_dir / "avoidance_track.png")
    plot_estimates(estimates, truth, world, report_dir / "estimates.png")
    plot_altitude_profile(truth, world, report_dir / "altitude_profile.png")
