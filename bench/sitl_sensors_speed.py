"""Speed of the SITL with its sensors on: both cameras at 30 fps, 640x480, plus the laser.

Flies examples/city.toml (a 4 x 4 city, both cameras, the laser) as `sitl run --speedup 0`
does -- the same attachments, in this process -- with the cameras set to --fps at
--width x --height, and prints:
  real_time_factor             simulated seconds per wall second, cameras on
  real_time_factor_cpu         the same per CPU second of this process (immune to other
                               processes sharing the cores)
  real_time_factor_no_cameras  the same flight with the cameras off (laser, collisions on)
  faster_than_real_time        real_time_factor > 1
  cameras.<name>.frames_per_sim_s    frames rendered per simulated second (the schedule)
  cameras.<name>.frames_per_wall_s   frames the camera achieves per wall second
  camera_ms_per_frame          wall ms of one frame (render + JPEG + MAVLink packing),
                               from the difference of the two runs
With --udp the video leaves through a real `--mavlink udpout:127.0.0.1:PORT` link to a
local socket this process drains (sending costs included). Each figure is the best of
--repeats runs. `--json` prints one JSON object last.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import json  # noqa: E402
import socket  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

from sitl.cli import RunOptions  # noqa: E402
from sitl.scenario import Scenario, load_scenario  # noqa: E402
from sitl.sensor_streams import SensorStreams, vehicle_attachments  # noqa: E402
from sitl.simulation import Simulation  # noqa: E402
from sitl.world_config import CamerasConfig  # noqa: E402

CITY = Path(__file__).resolve().parents[1] / "examples" / "city.toml"


class _UdpSink:
    """A local UDP socket drained by a thread, counting what arrives."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 * 1024 * 1024)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.1)
        self.port = int(self.sock.getsockname()[1])
        self.bytes = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._drain, daemon=True)
        self._thread.start()

    def _drain(self) -> None:
        while not self._stop.is_set():
            try:
                self.bytes += len(self.sock.recv(65536))
            except TimeoutError:
                continue
            except OSError:
                return

    def close(self) -> None:
        self._stop.set()
        self._thread.join()
        self.sock.close()


def _scenario(fps: float, width: int, height: int, cameras: bool, sim_s: float) -> Scenario:
    base = load_scenario(CITY)
    if base.camera is None:
        raise RuntimeError(f"{CITY} has no [camera] section")
    front = dataclasses.replace(base.camera.front, enabled=cameras, fps=fps, width_px=width,
                                height_px=height)
    side = dataclasses.replace(base.camera.side, enabled=cameras, fps=fps, width_px=width,
                               height_px=height)
    return dataclasses.replace(base, duration_s=sim_s,
                               camera=CamerasConfig(front=front, side=side))


def _run(scenario: Scenario, udp: bool) -> dict[str, Any]:
    sink = _UdpSink() if udp else None
    urls = (f"udpout:127.0.0.1:{sink.port}",) if sink is not None else ()
    sim = Simulation.from_scenario(scenario)
    attachments = vehicle_attachments(sim, RunOptions(scenario=CITY, mavlink=urls), scenario)
    try:
        for a in attachments:
            a.start(sim)
        wall0, cpu0 = time.perf_counter(), time.process_time()
        sim.run_until(scenario.duration_s)
        wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    finally:
        for a in reversed(attachments):
            a.stop(sim)
        if sink is not None:
            time.sleep(0.2)
            sink.close()
    streams = next(a for a in attachments if isinstance(a, SensorStreams))
    return {"wall_s": wall, "cpu_s": cpu, "sim_s": sim.time_s, "streams": streams,
            "udp_bytes": sink.bytes if sink is not None else None}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object last")
    parser.add_argument("--sim-s", type=float, default=15.0, help="simulated seconds a run")
    parser.add_argument("--fps", type=float, default=30.0)
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--height", type=int, default=480)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--udp", action="store_true",
                        help="send through a real udpout link to a local socket")
    args = parser.parse_args(argv)
    if args.repeats < 1 or not args.sim_s > 0.0 or not args.fps > 0.0:
        parser.error("--repeats must be >= 1, --sim-s and --fps > 0")
    on = _scenario(args.fps, args.width, args.height, True, args.sim_s)
    off = _scenario(args.fps, args.width, args.height, False, args.sim_s)
    runs_on = [_run(on, args.udp) for _ in range(args.repeats)]
    runs_off = [_run(off, args.udp) for _ in range(args.repeats)]
    best_on = min(runs_on, key=lambda r: r["wall_s"])
    best_off = min(runs_off, key=lambda r: r["wall_s"])
    streams: SensorStreams = best_on["streams"]
    frames_total = sum(c.counters.frames_sent for c in streams.cameras)
    cameras = {
        c.name: {
            "frames_sent": c.counters.frames_sent,
            "frames_per_sim_s": c.counters.frames_sent / best_on["sim_s"],
            "frames_per_wall_s": c.counters.frames_sent / best_on["wall_s"],
        }
        for c in streams.cameras
    }
    figures = {
        "sim_s": best_on["sim_s"],
        "fps": args.fps,
        "resolution": f"{args.width}x{args.height}",
        "udp": args.udp,
        "real_time_factor": best_on["sim_s"] / best_on["wall_s"],
        "real_time_factor_cpu": best_on["sim_s"] / max(best_on["cpu_s"], 1e-9),
        "real_time_factor_no_cameras": best_off["sim_s"] / best_off["wall_s"],
        "faster_than_real_time": best_on["sim_s"] / best_on["wall_s"] > 1.0,
        "cameras": cameras,
        "camera_ms_per_frame": 1000.0 * (best_on["wall_s"] - best_off["wall_s"])
        / max(frames_total, 1),
        "udp_bytes_received": best_on["udp_bytes"],
    }
    for key, value in figures.items():
        print(f"{key:30s} {value}")
    if args.json:
        print(json.dumps(figures))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
