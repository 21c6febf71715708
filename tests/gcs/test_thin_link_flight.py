"""A flight over a 57,600-baud telemetry radio with the camera on: telemetry and setpoints have
the radio to themselves, video has its own bandwidth-limited link whose full queue drops whole
frames, and the setpoints keep their rate and latency (`gcs fly`, SITL process, UDP loopback)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"

THIN_LINK = """[link]
video_delay_s = 0.33
telemetry_bandwidth_bps = 57600
video_bandwidth_bps = 500000
"""


def test_setpoints_keep_rate_and_latency_on_a_57600_baud_link_with_video_on(
        tmp_path: Path) -> None:
    text = (EXAMPLES / "single_obstacles.toml").read_text(encoding="utf-8")
    assert "[link]\nvideo_delay_s = 0.33\n" in text
    text = text.replace("duration_s = 110", "duration_s = 15").replace(
        "[link]\nvideo_delay_s = 0.33\n", THIN_LINK)
    scenario = tmp_path / "thin_link.toml"
    scenario.write_text(text, encoding="utf-8")
    out = tmp_path / "report"
    proc = subprocess.run([sys.executable, "-m", "gcs", "fly", "--scenario", str(scenario),
                           "--speedup", "2", "--report-dir", str(out)],
                          capture_output=True, text=True, timeout=240, cwd=EXAMPLES.parent)
    assert proc.returncode == 0, proc.stderr[-3000:]
    rep = json.loads((out / "report.json").read_text(encoding="utf-8"))
    # The radio: 5,760 bytes/s both ways, a one-second queue, nothing of it dropped.
    radio = rep["telemetry_links"][0]
    for direction in ("downlink", "uplink"):
        assert radio[direction]["bandwidth_bytes_per_s"] == 5760.0
        assert radio[direction]["items_dropped_queue_full"] == 0
    # The setpoints arrive at the behaviour's 25 Hz, computed from telemetry a few steps old.
    assert abs(rep["setpoint_rate_received_hz"] - 25.0) < 2.5
    assert rep["setpoint_age_ms"]["p99"] < 150.0
    # The video link (500 kbit/s) cannot carry 15 frames/s of 320x240: its full queue drops
    # whole frames; the SITL counts them, the daemon sees the rest.
    video = rep["video_link"]
    assert video["bandwidth_bytes_per_s"] == 50_000.0
    camera = rep["cameras"]["front"]
    assert video["frames_dropped_queue_full"] > 0
    assert camera["frames_dropped"] == video["frames_dropped_queue_full"]
    received = rep["gcs"]["frames_received"]
    assert 0 < received <= camera["frames_sent"] - camera["frames_dropped"]
    # ... and the aircraft still clears the post.
    assert rep["collided"] is False
    assert rep["min_clearance_m"] > 4.0
    print(json.dumps({"setpoint_rate_received_hz": rep["setpoint_rate_received_hz"],
                      "setpoint_age_ms": rep["setpoint_age_ms"],
                      "frames_sent": camera["frames_sent"],
                      "frames_dropped_queue_full": video["frames_dropped_queue_full"],
                      "frames_received": received}))
