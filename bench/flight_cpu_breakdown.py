"""Where one sweep flight's CPU goes, timed without cProfile's per-call distortion.

cProfile charges every Python call a fixed cost, so it inflates code made of many small calls
(the ~40,000 video packets of a flight) several times over against code that spends its time
inside OpenCV or numpy. This bench instead wraps a fixed list of the flight's hot calls in
`time.process_time` accumulators (one wrapper per call, about a microsecond each) and flies
sweep run `--index` of `--scenario` in this process exactly as `gcs sweep` does
(`flighttest.sweep.randomised_scenario`, `run_one`). It prints each part's inclusive CPU
seconds and share of the flight's CPU time; indented parts are inside the part above (the
truth checks and the SITL parts are called by the harness, the others by the pipeline).
The wrappers' own cost is in the total and, for the per-packet parser, in its row.

    .venv/bin/python bench/flight_cpu_breakdown.py [--duration 40] [--index 0] [--json]
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]


def _parts() -> list[tuple[str, Any, str]]:
    """(label, owner, attribute) of every timed call; labels indented under their caller."""
    import gcs.behaviours.obstacle_tracks as tracks
    import gcs.pipeline as pipeline
    import gcs.video_receiver as receiver
    import sitl.mavlink_vehicle_base as vehicle
    import sitl.render as render
    import sitl.simulation as simulation
    import sitl.video_sender as sender
    import sitl.world as world

    return [
        ("SITL Simulation.step", simulation.Simulation, "step"),
        ("SITL MAVLink layer (service)", vehicle.VehicleBase, "service"),
        ("camera render", render.CameraRenderer, "render"),
        ("JPEG encode + video packets (frame_packets)", sender.VideoSender, "frame_packets"),
        ("truth: World.clearance_m", world.World, "clearance_m"),
        ("GCS MAVLink parsing (parse_buffer)", receiver.MavlinkVideoParser, "parse_buffer"),
        ("ground station (Pipeline.on_message)", pipeline.Pipeline, "on_message"),
        ("  video reassembly (VideoReceiver.feed)", receiver.VideoReceiver, "feed"),
        ("    JPEG decode + frame (_finish)", receiver.VideoReceiver, "_finish"),
        ("  camera frame (Pipeline._on_frame)", pipeline.Pipeline, "_on_frame"),
        ("    segmentation (segment)", tracks, "segment"),
        ("    bearing geometry (bearing_elevation_from_pixels)", tracks,
         "bearing_elevation_from_pixels"),
        ("    ObstacleTracker.add_frame", tracks.ObstacleTracker, "add_frame"),
        ("  Pipeline._tick (behaviour, modes, setpoints)", pipeline.Pipeline, "_tick"),
    ]


def _timed(original: Callable[..., Any], label: str, cpu_s: dict[str, float],
           calls: dict[str, int]) -> Callable[..., Any]:
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        start = time.process_time()
        try:
            return original(*args, **kwargs)
        finally:
            cpu_s[label] += time.process_time() - start
            calls[label] += 1
    return wrapper


def measure(scenario_path: Path, index: int, duration_s: float | None) -> dict[str, Any]:
    from flighttest.scenario import load_flight_scenario
    from flighttest.sweep import SweepOptions, randomised_scenario, run_one

    parts = _parts()
    cpu_s = {label: 0.0 for label, _, _ in parts}
    calls = {label: 0 for label, _, _ in parts}
    originals = [(owner, name, getattr(owner, name)) for _, owner, name in parts]
    for (label, owner, name), (_, _, original) in zip(parts, originals, strict=True):
        setattr(owner, name, _timed(original, label, cpu_s, calls))
    try:
        options = SweepOptions(runs=index + 1, duration_s=duration_s)
        scenario = randomised_scenario(load_flight_scenario(scenario_path), index, options)
        start = time.process_time()
        result = run_one((scenario, options, None))
        total = time.process_time() - start
    finally:
        for owner, name, original in originals:
            setattr(owner, name, original)
    return {
        "scenario": scenario.name,
        "duration_s": scenario.duration_s if duration_s is None else duration_s,
        "total_cpu_s": total,
        "min_clearance_m": result.get("min_clearance_m"),
        "parts_cpu_s": {k.strip(): v for k, v in cpu_s.items()},
        "parts_share": {k.strip(): v / total for k, v in cpu_s.items()},
        "parts_calls": {k.strip(): v for k, v in calls.items()},
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", type=Path, default=ROOT / "examples/single_obstacles.toml")
    parser.add_argument("--index", type=int, default=0, help="sweep run index (default 0)")
    parser.add_argument("--duration", type=float, default=None,
                        help="seconds to fly (default: the scenario's duration)")
    parser.add_argument("--json", action="store_true", help="last line: one JSON object")
    args = parser.parse_args(argv)
    if args.index < 0:
        parser.error("--index must be >= 0")
    if args.duration is not None and not args.duration > 0:
        parser.error("--duration must be > 0")
    figures = measure(args.scenario, args.index, args.duration)
    print(f"{figures['scenario']}, {figures['duration_s']:.0f} s flown: "
          f"{figures['total_cpu_s']:.2f} CPU s")
    for label, _, _ in _parts():
        key = label.strip()
        print(f"  {label:58s} {figures['parts_cpu_s'][key]:7.3f} s "
              f"{100 * figures['parts_share'][key]:5.1f} % ({figures['parts_calls'][key]} calls)")
    if args.json:
        print(json.dumps(figures, sort_keys=True))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
