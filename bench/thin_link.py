"""Setpoints and video on a thin radio link: one avoidance flight per link setting.

Flies examples/single_obstacles.toml (cut to --duration-s) with `gcs fly` (SITL process in
lockstep, daemon, UDP loopback), the scenario's [link] given telemetry_bandwidth_bps and
video_bandwidth_bps, and prints for each setting: the setpoints the aircraft obeyed (rate, age
p50 / p99 on the vehicle clock: telemetry down, the daemon, setpoints up), the radio's drops,
the video frames sent, dropped by the video link's full queue and received by the daemon, and
whether the post was cleared. Settings: the thin link (57,600 baud, 500 kbit/s video by
default) and, with --baseline, unlimited links. With --json the last line is one JSON object.

    .venv/bin/python bench/thin_link.py [--telemetry-bps 57600] [--video-bps 500000]
                                        [--duration-s 15] [--baseline] [--json]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]


def fly(telemetry_bps: float | None, video_bps: float | None, duration_s: float,
        workdir: Path) -> dict[str, Any]:
    text = (ROOT / "examples" / "single_obstacles.toml").read_text(encoding="utf-8")
    link = "[link]\nvideo_delay_s = 0.33\n"
    if link not in text or "duration_s = 110" not in text:
        raise SystemExit("examples/single_obstacles.toml changed: update bench/thin_link.py")
    extra = "".join(f"{key} = {value}\n" for key, value in (
        ("telemetry_bandwidth_bps", telemetry_bps), ("video_bandwidth_bps", video_bps))
        if value is not None)
    scenario = workdir / "scenario.toml"
    scenario.write_text(text.replace("duration_s = 110", f"duration_s = {duration_s}")
                        .replace(link, link + extra), encoding="utf-8")
    out = workdir / "report"
    proc = subprocess.run([sys.executable, "-m", "gcs", "fly", "--scenario", str(scenario),
                           "--speedup", "2", "--report-dir", str(out)],
                          capture_output=True, text=True, cwd=ROOT)
    if proc.returncode != 0:
        raise SystemExit(proc.stderr[-2000:])
    rep = json.loads((out / "report.json").read_text(encoding="utf-8"))
    radio = rep["telemetry_links"][0]
    camera = rep["cameras"]["front"]
    return {
        "telemetry_bps": telemetry_bps, "video_bps": video_bps,
        "setpoint_rate_hz": rep["setpoint_rate_received_hz"],
        "setpoint_age_ms_p50": rep["setpoint_age_ms"]["p50"],
        "setpoint_age_ms_p99": rep["setpoint_age_ms"]["p99"],
        "radio_dropped": radio["downlink"]["items_dropped_queue_full"]
        + radio["uplink"]["items_dropped_queue_full"],
        "frames_sent": camera["frames_sent"],
        "frames_dropped_queue_full": rep["video_link"]["frames_dropped_queue_full"],
        "frames_received": rep["gcs"]["frames_received"],
        "collided": rep["collided"], "min_clearance_m": round(rep["min_clearance_m"], 2),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--telemetry-bps", type=float, default=57600.0)
    parser.add_argument("--video-bps", type=float, default=500000.0)
    parser.add_argument("--duration-s", type=float, default=15.0)
    parser.add_argument("--baseline", action="store_true", help="also fly unlimited links")
    parser.add_argument("--json", action="store_true", help="last line: one JSON object")
    args = parser.parse_args(argv)
    settings: list[tuple[str, float | None, float | None]] = [
        ("thin", args.telemetry_bps, args.video_bps)]
    if args.baseline:
        settings.append(("unlimited", None, None))
    figures: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, telemetry, video in settings:
            workdir = Path(tmp) / name
            workdir.mkdir()
            figures[name] = fly(telemetry, video, args.duration_s, workdir)
            f = figures[name]
            print(f"{name}: setpoints {f['setpoint_rate_hz']} Hz, age p50 "
                  f"{f['setpoint_age_ms_p50']} ms p99 {f['setpoint_age_ms_p99']} ms, radio "
                  f"dropped {f['radio_dropped']}; frames {f['frames_sent']} sent, "
                  f"{f['frames_dropped_queue_full']} dropped (queue full), "
                  f"{f['frames_received']} received; collided {f['collided']}")
    if args.json:
        print(json.dumps(figures, sort_keys=True))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
