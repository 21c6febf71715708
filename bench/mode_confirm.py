"""How soon the SITL confirms a mode change, as the daemon sees it (issue 20: GUIDED was
confirmed 137 ms after the request here, 23 ms on ArduPlane 4.7-dev).

A `sitl run` vehicle (kinematic, real time, UDP loopback) is switched GUIDED <-> AUTO with
MAV_CMD_DO_SET_MODE `--requests` times, at random instants. For each request: wall time from
the send to its COMMAND_ACK, and to the first autopilot HEARTBEAT carrying the new
custom_mode -- what `gcs.vehicle_link.VehicleLink.set_mode` and the pipeline's ModeManager
wait for. Figures: median, p95 and max of both. Run it with PYTHONPATH pointing at another
tree to measure that tree's SITL. With --json the last line is one JSON object.

    .venv/bin/python bench/mode_confirm.py [--requests 20] [--seed 1] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import random
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav

ROOT = Path(__file__).resolve().parents[1]

SCENARIO = """
name = "mode_confirm"
duration_s = 600
seed = 1
[aircraft]
model = "kinematic"
airspeed_mps = 20.0
altitude_m = 80.0
[[waypoints]]
north_m = 400.0
east_m = 0.0
altitude_m = 80.0
[[waypoints]]
north_m = 400.0
east_m = 400.0
altitude_m = 80.0
"""

GUIDED, AUTO = 15, 10


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def request(m: mavutil.mavfile, mode: int, timeout_s: float = 5.0) -> tuple[float, float]:
    """(ms to the COMMAND_ACK, ms to the HEARTBEAT with `mode`) of one DO_SET_MODE."""
    while m.recv_match(blocking=False) is not None:
        pass
    sent = time.monotonic()
    m.mav.command_long_send(1, 1, mav.MAV_CMD_DO_SET_MODE, 0,
                            mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode, 0, 0, 0, 0, 0)
    ack_ms = float("nan")
    while time.monotonic() - sent < timeout_s:
        msg = m.recv_match(type=["COMMAND_ACK", "HEARTBEAT"], blocking=True, timeout=0.5)
        if msg is None:
            continue
        now_ms = 1e3 * (time.monotonic() - sent)
        if msg.get_type() == "COMMAND_ACK" and msg.command == mav.MAV_CMD_DO_SET_MODE:
            if msg.result != mav.MAV_RESULT_ACCEPTED:
                raise RuntimeError(f"mode {mode} refused: {msg.result}")
            ack_ms = now_ms
        elif (msg.get_type() == "HEARTBEAT" and msg.get_srcComponent() == 1
              and msg.custom_mode == mode):
            return ack_ms, now_ms
    raise TimeoutError(f"mode {mode} not confirmed within {timeout_s} s")


def measure(requests: int, seed: int) -> dict[str, float | int]:
    rng = random.Random(seed)
    port = free_udp_port()
    with tempfile.TemporaryDirectory() as tmp:
        scenario = Path(tmp) / "scenario.toml"
        scenario.write_text(SCENARIO)
        m = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255,
                                       source_component=190)
        proc = subprocess.Popen(
            [sys.executable, "-m", "sitl", "run", "--scenario", str(scenario), "--mavlink",
             f"udpout:127.0.0.1:{port}", "--speedup", "1", "--report-dir",
             str(Path(tmp) / "report")],
            cwd=tmp, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL)
        try:
            if m.recv_match(type="HEARTBEAT", blocking=True, timeout=30) is None:
                raise RuntimeError("the SITL never sent a HEARTBEAT")
            acks, beats = [], []
            for k in range(requests):
                time.sleep(rng.uniform(0.2, 1.2))  # a random phase against the 1 Hz beat
                ack_ms, beat_ms = request(m, GUIDED if k % 2 == 0 else AUTO)
                acks.append(ack_ms)
                beats.append(beat_ms)
        finally:
            proc.terminate()
            proc.wait(30)
            m.close()
    a, b = np.array(acks), np.array(beats)
    return {
        "requests": requests,
        "ack_ms_p50": float(np.nanpercentile(a, 50)),
        "ack_ms_p95": float(np.nanpercentile(a, 95)),
        "confirm_ms_p50": float(np.percentile(b, 50)),
        "confirm_ms_p95": float(np.percentile(b, 95)),
        "confirm_ms_max": float(b.max()),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--requests", type=int, default=20)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--json", action="store_true", help="last line: one JSON object")
    args = parser.parse_args()
    r = measure(args.requests, args.seed)
    print(f"{r['requests']} mode requests: COMMAND_ACK p50 {r['ack_ms_p50']:.1f} ms "
          f"p95 {r['ack_ms_p95']:.1f} ms; HEARTBEAT with the new mode p50 "
          f"{r['confirm_ms_p50']:.1f} ms p95 {r['confirm_ms_p95']:.1f} ms "
          f"max {r['confirm_ms_max']:.1f} ms")
    if args.json:
        print(json.dumps(r))


if __name__ == "__main__":
    main()
