"""What serving the live web view costs the flight loop (docs/web.md: never on the flight path).

The same `gcs fly` flight (examples/single_obstacles.toml by default, cut to --duration
seconds) is flown twice: without the web view, then with ``--web`` serving --clients watching
clients (each a WebSocket and an MJPEG stream, read as fast as they come) and one stalled
client (a WebSocket and an MJPEG stream opened with a 4 KiB receive buffer, never read). The
clients run in this process, the daemon in `gcs fly`'s. Figures, per flight and as ratios
with / without:

* loop_latency_ms_p50 / p99: frame received -> setpoint sent (gcs.latency);
* setpoint_rate_hz, setpoints_sent, frames_dropped;
* with the view: WebSocket messages and MJPEG frames the watching clients received, and the
  server's counters (messages it dropped for the stalled client, frames it encoded).

The machine's load moves the latency figures by itself; compare the ratios over a few runs.

    python bench/web_view_load.py [--clients 2] [--duration 60] [--speedup 2] [--json]
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import os
import re
import socket
import sys
import tempfile
from pathlib import Path
from typing import Any

import aiohttp

ROOT = Path(__file__).resolve().parents[1]
TOKEN = "bench-web-view-token-0123456789"


def _scenario(path: Path, duration_s: float, out: Path) -> Path:
    text = path.read_text(encoding="utf-8")
    text, n = re.subn(r"(?m)^duration_s\s*=.*$", f"duration_s = {duration_s:g}", text)
    if n != 1:
        raise SystemExit(f"{path}: no single duration_s line to replace")
    out.write_text(text, encoding="utf-8")
    return out


async def _watch(url: str, counts: dict[str, int], stop: asyncio.Event) -> None:
    async with aiohttp.ClientSession() as http:
        async def ws_reader() -> None:
            async with http.ws_connect(url + "ws") as ws:
                async for _msg in ws:
                    counts["ws_messages"] += 1

        async def mjpeg_reader() -> None:
            async with http.get(url + "video/1/1.mjpg") as response:
                reader = aiohttp.MultipartReader.from_response(response)
                while True:
                    part = await reader.next()
                    if part is None:
                        return
                    await part.read()  # type: ignore[union-attr]
                    counts["mjpeg_frames"] += 1

        tasks = [asyncio.create_task(ws_reader()), asyncio.create_task(mjpeg_reader())]
        await stop.wait()
        for task in tasks:
            task.cancel()
        for task in tasks:
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await task


def _stalled(host: str, port: int) -> list[socket.socket]:
    """A WebSocket upgrade and an MJPEG request on sockets that are never read."""
    socks = []
    for request in (
            f"GET /ws HTTP/1.1\r\nHost: {host}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
            f"Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n",
            f"GET /video/1/1.mjpg HTTP/1.1\r\nHost: {host}\r\n\r\n"):
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        sock.connect((host, port))
        sock.sendall(request.encode())
        socks.append(sock)
    return socks


async def _fly(scenario: Path, speedup: float, report: Path, clients: int) -> dict[str, Any]:
    args = [sys.executable, "-m", "gcs", "fly", "--scenario", str(scenario), "--speedup",
            repr(speedup), "--report-dir", str(report)]
    env = {k: v for k, v in os.environ.items() if not k.startswith("GCS_")}
    if clients >= 0:
        args += ["--web", "127.0.0.1:0"]
        env["GCS_WEB_TOKEN"] = TOKEN
    proc = await asyncio.create_subprocess_exec(*args, cwd=ROOT, env=env,
                                                stdout=asyncio.subprocess.PIPE,
                                                stderr=asyncio.subprocess.DEVNULL)
    assert proc.stdout is not None
    counts = {"ws_messages": 0, "mjpeg_frames": 0}
    stop = asyncio.Event()
    watchers: list[asyncio.Task[None]] = []
    stalled: list[socket.socket] = []
    lines: list[str] = []
    while True:
        raw = await proc.stdout.readline()
        if not raw:
            break
        line = raw.decode(errors="replace").rstrip("\n")
        lines.append(line)
        match = re.match(r"web view: (http://([\d.]+):(\d+)/)$", line)
        if match:
            url, host, port = match.group(1), match.group(2), int(match.group(3))
            watchers = [asyncio.create_task(_watch(url, counts, stop)) for _ in range(clients)]
            stalled = _stalled(host, port)
    await proc.wait()
    stop.set()
    for task in watchers:
        await task
    for sock in stalled:
        sock.close()
    if proc.returncode != 0:
        raise SystemExit(f"gcs fly failed ({proc.returncode}): " + "\n".join(lines[-5:]))
    merged = json.loads((report / "report.json").read_text(encoding="utf-8"))
    gcs = merged["gcs"]
    out: dict[str, Any] = {k: gcs[k] for k in ("loop_latency_ms_p50", "loop_latency_ms_p99",
                                               "setpoint_rate_hz", "setpoints_sent",
                                               "frames_dropped")}
    if clients >= 0:
        web = gcs.get("web", {})
        out.update(counts)
        out.update({f"server_{k}": web.get(k) for k in (
            "ws_messages_sent", "ws_messages_dropped", "mjpeg_frames_encoded",
            "sampler_errors")})
    return out


def _ratio(a: Any, b: Any) -> float | None:
    return None if not a or b is None else float(b) / float(a)


def main() -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--scenario", type=Path, default=ROOT / "examples/single_obstacles.toml")
    parser.add_argument("--clients", type=int, default=2, help="watching clients (>= 0)")
    parser.add_argument("--duration", type=float, default=60.0, help="seconds flown")
    parser.add_argument("--speedup", type=float, default=2.0)
    parser.add_argument("--json", action="store_true", help="print one JSON object last")
    args = parser.parse_args()
    if args.clients < 0 or not args.duration > 0 or not args.speedup > 0:
        parser.error("--clients >= 0, --duration > 0, --speedup > 0")
    with tempfile.TemporaryDirectory() as tmp:
        scenario = _scenario(args.scenario, args.duration, Path(tmp) / "bench.toml")
        without = asyncio.run(_fly(scenario, args.speedup, Path(tmp) / "without", -1))
        with_web = asyncio.run(_fly(scenario, args.speedup, Path(tmp) / "with", args.clients))
    figures: dict[str, Any] = {"scenario": args.scenario.name, "duration_s": args.duration,
                               "speedup": args.speedup, "clients": args.clients,
                               "without_web": without, "with_web": with_web}
    for key in ("loop_latency_ms_p50", "loop_latency_ms_p99", "setpoint_rate_hz"):
        figures[f"{key}_ratio"] = _ratio(without[key], with_web[key])
    for name, run in (("without web", without), (f"with web, {args.clients} clients", with_web)):
        print(f"{name}: loop latency p50 {run['loop_latency_ms_p50']:.2f} ms, p99 "
              f"{run['loop_latency_ms_p99']:.2f} ms, setpoints {run['setpoints_sent']} at "
              f"{run['setpoint_rate_hz']:.2f} Hz, frames dropped {run['frames_dropped']}")
    print(f"clients received {with_web['ws_messages']} WebSocket messages and "
          f"{with_web['mjpeg_frames']} MJPEG frames; the server dropped "
          f"{with_web['server_ws_messages_dropped']} messages (the stalled client's)")
    for key in ("loop_latency_ms_p50", "loop_latency_ms_p99", "setpoint_rate_hz"):
        value = figures[f"{key}_ratio"]
        print(f"{key} with / without: {'-' if value is None else f'{value:.3f}'}")
    if args.json:
        print(json.dumps(figures))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
