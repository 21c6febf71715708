"""The daemon's memory under a flood: RSS of a `gcs run` process while a flooder hits its port.

Starts `gcs run --connect udpin:127.0.0.1:PORT` (behaviour none), then floods the port from
two sources for --duration-s (default 600 s, the issue's ten minutes) at --rate frames a second:
the "vehicle" (system 1: HEARTBEAT, ATTITUDE with absurd values and backward time stamps,
truncated and corrupted packets, random bytes) and a second address claiming system 1 (refused
by peer locking) plus fresh system ids (refused by allowed_system_ids). Samples the daemon's
VmRSS every --sample-s and prints the series, the growth over the first and the second half (MB
a second), and the daemon's refusal counters from its report. With --json the last line is one
JSON object.

    .venv/bin/python bench/flood_memory.py [--duration-s 600] [--rate 2000] [--json]
    .venv/bin/python bench/flood_memory.py --send-only PORT --duration-s 5   # the flooder alone
"""

from __future__ import annotations

import argparse
import json
import random
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

ROOT = Path(__file__).resolve().parents[1]


def flood(port: int, duration_s: float, rate_hz: float, seed: int = 21) -> int:
    """Send the flood to 127.0.0.1:`port` for `duration_s`; the number of datagrams sent."""
    rng = random.Random(seed)
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vehicle.bind(("127.0.0.1", 0))
    intruder = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    intruder.bind(("127.0.0.1", 0))
    target = ("127.0.0.1", port)
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    strangers = mavlink2.MAVLink(None, srcSystem=2, srcComponent=1)
    start = time.monotonic()
    sent = 0
    boot_ms = 0

    def heartbeat(link: mavlink2.MAVLink, mode: int) -> bytes:
        return bytes(link.heartbeat_encode(
            mavlink2.MAV_TYPE_FIXED_WING, mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA,
            mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode,
            mavlink2.MAV_STATE_ACTIVE).pack(link))

    while (elapsed := time.monotonic() - start) < duration_s:
        due = int(elapsed * rate_hz)
        while sent < due:
            kind = sent % 10
            boot_ms += 1
            if kind == 0:
                vehicle.sendto(heartbeat(mav, 10), target)
            elif kind in (1, 2, 3):
                stamp = boot_ms if kind == 1 else rng.randrange(0, 2**32)
                vehicle.sendto(bytes(mav.attitude_encode(
                    stamp, rng.uniform(-1e6, 1e6), float("nan") if kind == 3 else 0.1,
                    0.0, 0.0, 0.0, 0.0).pack(mav)), target)
            elif kind == 4:
                packet = bytearray(mav.attitude_encode(boot_ms, 0.0, 0.0, 0.0, 0, 0, 0).pack(mav))
                packet[-1] ^= 0xFF
                vehicle.sendto(bytes(packet), target)
            elif kind == 5:
                vehicle.sendto(rng.randbytes(rng.randrange(1, 280)), target)
            elif kind == 6:
                intruder.sendto(heartbeat(mav, 11), target)
            elif kind == 7:
                intruder.sendto(bytes(mav.attitude_encode(
                    boot_ms + 600_000, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0).pack(mav)), target)
            elif kind == 8:
                strangers.srcSystem = rng.randrange(2, 256)
                vehicle.sendto(heartbeat(strangers, 10), target)
            else:
                packet = bytes(mav.global_position_int_encode(
                    boot_ms, 0, 0, 0, 0, 0, 0, 0, 0).pack(mav))
                vehicle.sendto(packet[: len(packet) // 2], target)
            sent += 1
        time.sleep(0.002)
    vehicle.close()
    intruder.close()
    return sent


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    raise RuntimeError(f"no VmRSS for process {pid}")


def free_udp_port() -> int:
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = int(probe.getsockname()[1])
    probe.close()
    return port


def run(duration_s: float, rate_hz: float, sample_s: float) -> dict[str, Any]:
    port = free_udp_port()
    with tempfile.TemporaryDirectory() as tmp:
        report_path = Path(tmp) / "report.json"
        daemon = subprocess.Popen(
            [sys.executable, "-m", "gcs", "run", "--connect", f"udpin:127.0.0.1:{port}",
             "--report", str(report_path)], cwd=ROOT, stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        try:
            assert daemon.stderr is not None
            for raw in daemon.stderr:
                if b"event=started" in raw:
                    break
            flooder = subprocess.Popen(
                [sys.executable, __file__, "--send-only", str(port), "--duration-s",
                 str(duration_s), "--rate", str(rate_hz)], cwd=ROOT, stdout=subprocess.PIPE)
            start = time.monotonic()
            samples: list[tuple[float, float]] = []
            while flooder.poll() is None:
                samples.append((round(time.monotonic() - start, 2), round(rss_mb(daemon.pid), 2)))
                time.sleep(sample_s)
            sent = int((flooder.stdout.read() if flooder.stdout else b"0").strip() or 0)
        finally:
            daemon.send_signal(signal.SIGTERM)
            stop_started = time.monotonic()
            try:
                _, tail = daemon.communicate(timeout=60)
            except subprocess.TimeoutExpired:
                daemon.kill()
                _, tail = daemon.communicate()
            stop_s = time.monotonic() - stop_started
        log_lines = tail.count(b"\n")
        report = json.loads(report_path.read_text()) if report_path.exists() else {}
    half = len(samples) // 2

    def slope(part: list[tuple[float, float]]) -> float | None:
        if len(part) < 2 or part[-1][0] <= part[0][0]:
            return None
        return round((part[-1][1] - part[0][1]) / (part[-1][0] - part[0][0]), 4)

    return {
        "duration_s": duration_s, "rate_hz": rate_hz, "datagrams_sent": sent,
        "rss_start_mb": samples[0][1] if samples else None,
        "rss_end_mb": samples[-1][1] if samples else None,
        "rss_max_mb": max(s[1] for s in samples) if samples else None,
        "growth_first_half_mb_per_s": slope(samples[: half + 1]),
        "growth_second_half_mb_per_s": slope(samples[half:]),
        "daemon_log_lines_after_start": log_lines,
        "refusals": report.get("refusals"),
        "daemon_exit_status": daemon.returncode, "daemon_stop_s": round(stop_s, 2),
        "samples": samples,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration-s", type=float, default=600.0)
    parser.add_argument("--rate", type=float, default=2000.0)
    parser.add_argument("--sample-s", type=float, default=1.0)
    parser.add_argument("--send-only", type=int, default=None, metavar="PORT")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    if args.send_only is not None:
        print(flood(args.send_only, args.duration_s, args.rate), flush=True)
        return 0
    figures = run(args.duration_s, args.rate, args.sample_s)
    if not args.json:
        for key, value in figures.items():
            if key != "samples":
                print(f"{key}: {value}")
        print("rss (s, MB):", " ".join(f"{t:.0f}:{m:.1f}" for t, m in figures["samples"]))
    else:
        print(json.dumps(figures))
    return 0


if __name__ == "__main__":
    sys.exit(main())
