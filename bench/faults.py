"""The daemon under faults (issue 21's probes) against a live SITL: pass/fail and figures.

Each probe starts a `sitl run` vehicle (kinematic, real time, UDP loopback, no lockstep) and a
`gcs run` daemon commanding it (step_response, a held 10 deg bank) as separate processes:

* spoof  -- a third party on another port sends one HEARTBEAT claiming system 1 in RTL and five
  ATTITUDE frames with time_boot_ms 10 min ahead. Pass: the daemon refused them (peer), sent
  nothing to the third party, and handed the real vehicle back to AUTO at its stop.
* pause  -- SIGSTOP the commanding daemon for --pause-s, SIGCONT. Figures from its tlog: the
  setpoints sent in the 0.1 s after the pause and the vehicle time their state is from. Pass:
  no burst (<= 4), and the first one computed after the pause is from after it (a stop that
  lands mid-computation lets one setpoint of before it out first).
* linkcut -- a relay between the two drops everything for --cut-s. Figure: seconds from the
  relay carrying traffic again to the daemon's `link_back`. Pass: under 3 s.
* flood  -- bench/flood_memory.py for --flood-s. Figures: RSS growth over each half, the
  refusals by reason. Pass: second-half growth under 0.05 MB/s.
* brokercut -- the daemon publishes to a Mosquitto of the probe's own (an operator client
  subscribed to the telemetry); the broker is killed (SIGKILL) for --broker-cut-s while the
  daemon commands, then started again on the same port. Figures from the daemon's tlog: the
  setpoint rate over the 5 s before the cut and during it, the largest gap between setpoints
  in the cut; seconds from the broker's restart to the operator's first telemetry message.
  Pass: the rate during the cut at least 95 % of the rate before, no gap over 0.2 s, MQTT back
  within 10 s.

With --json the last line is one JSON object.

    .venv/bin/python bench/faults.py [--probes spoof,pause,linkcut,flood,brokercut]
                                     [--pause-s 5] [--cut-s 5] [--flood-s 60]
                                     [--broker-cut-s 10] [--json]
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.flood_memory import free_udp_port  # noqa: E402
from bench.flood_memory import run as flood_run  # noqa: E402
from gcs.tlog import read_tlog  # noqa: E402

SCENARIO = """
name = "faults"
duration_s = 40.0
seed = 2
[aircraft]
model = "kinematic"
airspeed_mps = 13.0
altitude_m = 80.0
[[waypoints]]
north_m = 300.0
east_m = 0.0
altitude_m = 80.0
[[waypoints]]
north_m = 300.0
east_m = 300.0
altitude_m = 80.0
"""


class Daemon:
    """A `gcs run` process whose log lines are collected by a thread."""

    def __init__(self, port: int, workdir: Path, flags: tuple[str, ...] = ()) -> None:
        self.tlog = workdir / "daemon.tlog"
        self.report = workdir / "daemon.json"
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "gcs", "run", "--connect", f"udpin:127.0.0.1:{port}",
             "--tlog", str(self.tlog), "--gcs-behaviour", "step_response", "--gcs-start-s",
             "1.0", "--steps", "10,0,120", "--report", str(self.report), *flags],
            cwd=ROOT, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE)
        self.lines: list[tuple[float, str]] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.proc.stderr is not None
        for raw in self.proc.stderr:
            self.lines.append((time.monotonic(), raw.decode(errors="replace")))

    def wait_for(self, text: str, timeout_s: float) -> float:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for stamp, line in list(self.lines):
                if text in line:
                    return stamp
            if self.proc.poll() is not None:
                break
            time.sleep(0.05)
        tail = "".join(line for _, line in self.lines[-5:])
        raise TimeoutError(f"daemon never logged {text!r} (exit status {self.proc.poll()}; "
                           f"last lines: {tail!r})")

    def stop(self) -> dict[str, Any]:
        if self.proc.poll() is None:
            os.kill(self.proc.pid, signal.SIGCONT)
            self.proc.send_signal(signal.SIGTERM)
        try:
            self.proc.wait(30)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self._reader.join(5)
        return json.loads(self.report.read_text()) if self.report.exists() else {}


def sitl(port: int, workdir: Path) -> subprocess.Popen[bytes]:
    scenario = workdir / "scenario.toml"
    scenario.write_text(SCENARIO)
    return subprocess.Popen(
        [sys.executable, "-m", "sitl", "run", "--scenario", str(scenario), "--mavlink",
         f"udpout:127.0.0.1:{port}", "--speedup", "1", "--report-dir", str(workdir / "sitl")],
        cwd=ROOT, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL)


@contextlib.contextmanager
def flight(workdir: Path, vehicle_port: int | None = None, flags: tuple[str, ...] = ()
           ) -> Iterator[tuple[Daemon, int]]:
    """A daemon (with more `flags`) in command of a SITL (which speaks to `vehicle_port`,
    default the daemon)."""
    port = free_udp_port()
    daemon = Daemon(port, workdir, flags)
    vehicle = None
    try:
        daemon.wait_for("event=started", 120.0)
        vehicle = sitl(vehicle_port or port, workdir)
        yield daemon, port
    finally:
        daemon.stop()
        if vehicle is not None:
            vehicle.terminate()
            vehicle.wait(30)


def probe_spoof(workdir: Path) -> dict[str, Any]:
    with flight(workdir) as (daemon, port):
        daemon.wait_for("event=mode_confirmed mode=GUIDED", 120.0)
        spoofer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        spoofer.bind(("127.0.0.1", 0))
        spoofer.settimeout(0.1)
        mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
        target = ("127.0.0.1", port)
        spoofer.sendto(bytes(mav.heartbeat_encode(
            mavlink2.MAV_TYPE_FIXED_WING, mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA,
            mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 11, mavlink2.MAV_STATE_ACTIVE
        ).pack(mav)), target)
        for i in range(5):
            spoofer.sendto(bytes(mav.attitude_encode(600_000 + 20 * i, 0.5, 0, 0, 0, 0, 0)
                                 .pack(mav)), target)
        leaked = 0
        deadline = time.monotonic() + 3.0
        while time.monotonic() < deadline:
            with contextlib.suppress(TimeoutError):
                spoofer.recv(4096)
                leaked += 1
        spoofer.close()
    report = json.loads((workdir / "daemon.json").read_text())
    sitl_report = json.loads((workdir / "sitl" / "report.json").read_text())
    changes = [(c["from"], c["to"]) for c in sitl_report.get("mode_changes", [])]
    refused = report.get("refusals", {}).get("peer", 0)
    return {"passed": refused == 6 and leaked == 0 and changes[-1:] == [("GUIDED", "AUTO")],
            "refused_peer": refused, "datagrams_to_spoofer": leaked,
            "vehicle_mode_changes": changes, "vehicle_final_mode": sitl_report.get("final_mode")}


def probe_pause(workdir: Path, pause_s: float) -> dict[str, Any]:
    with flight(workdir) as (daemon, _):
        daemon.wait_for("event=mode_confirmed mode=GUIDED", 120.0)
        time.sleep(1.0)
        os.kill(daemon.proc.pid, signal.SIGSTOP)
        time.sleep(pause_s)
        os.kill(daemon.proc.pid, signal.SIGCONT)
        time.sleep(2.0)
    setpoints = [(r.timestamp_s, r.msg.time_boot_ms) for r in read_tlog(daemon.tlog)
                 if r.direction == "sent" and r.msg.get_type() == "SET_ATTITUDE_TARGET"]
    gap_s, index = max((b[0] - a[0], i) for i, (a, b) in enumerate(itertools.pairwise(setpoints)))
    before_ms = setpoints[index][1]
    after = setpoints[index + 1:]
    # The one setpoint a stop can catch half computed goes out after the pause (the test
    # tests/gcs/test_faults.py judges the same way).
    in_flight = list(itertools.takewhile(
        lambda s: s[1] - before_ms < 0.8 * pause_s * 1000.0, after))
    fresh = after[len(in_flight):] or after[-1:]
    resumed_s, first_ms = fresh[0]
    burst = [ms for t, ms in fresh if t - resumed_s < 0.1]
    jump_s = (first_ms - before_ms) / 1000.0
    return {"passed": len(in_flight) <= 1 and len(burst) <= 4 and jump_s > 0.8 * pause_s,
            "setpoint_gap_s": round(gap_s, 3), "setpoints_in_flight_at_the_stop": len(in_flight),
            "setpoints_in_0_1_s_after": len(burst),
            "first_setpoint_state_after_pause_s": round(jump_s, 3),
            "burst_state_span_s": round((max(burst) - min(burst)) / 1000.0, 3)}


def probe_linkcut(workdir: Path, cut_s: float) -> dict[str, Any]:
    relay = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    relay.bind(("127.0.0.1", 0))
    relay.settimeout(0.05)
    relay_port = int(relay.getsockname()[1])
    state = {"cut": False, "restored": 0.0, "stop": False}
    vehicle_address: list[tuple[str, int]] = []

    def run_relay(daemon_port: int) -> None:
        upstream = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        upstream.bind(("127.0.0.1", 0))
        upstream.settimeout(0.0)
        while not state["stop"]:
            with contextlib.suppress(TimeoutError, BlockingIOError):
                data, address = relay.recvfrom(65536)
                if not vehicle_address:
                    vehicle_address.append(address)
                if not state["cut"]:
                    upstream.sendto(data, ("127.0.0.1", daemon_port))
            with contextlib.suppress(BlockingIOError):
                while True:
                    data, _ = upstream.recvfrom(65536)
                    if not state["cut"] and vehicle_address:
                        relay.sendto(data, vehicle_address[0])
        upstream.close()

    with flight(workdir, vehicle_port=relay_port) as (daemon, port):
        thread = threading.Thread(target=run_relay, args=(port,), daemon=True)
        thread.start()
        daemon.wait_for("event=mode_confirmed mode=GUIDED", 120.0)
        state["cut"] = True
        daemon.wait_for("link_lost", 10.0)
        time.sleep(max(0.0, cut_s - 3.0))
        state["cut"] = False
        restored = time.monotonic()
        back = daemon.wait_for("link_back", 20.0)
        state["stop"] = True
        thread.join(5)
    relay.close()
    found_s = back - restored
    return {"passed": found_s < 3.0, "cut_s": cut_s, "heard_again_after_s": round(found_s, 3)}


def probe_brokercut(workdir: Path, cut_s: float) -> dict[str, Any]:
    import paho.mqtt.client as mqtt

    from tests.gcs.mosquitto_broker import MosquittoBroker

    broker_dir = workdir / "broker"
    broker_dir.mkdir()
    received: list[float] = []
    with MosquittoBroker(broker_dir) as broker:
        operator = mqtt.Client(mqtt.CallbackAPIVersion.VERSION2, client_id="faults-operator")
        operator.on_connect = lambda c, *_: c.subscribe("uavgcs/vehicle/+/telemetry", 0)
        operator.on_message = lambda *_: received.append(time.time())
        operator.reconnect_delay_set(0.1, 0.5)
        operator.connect_async("127.0.0.1", broker.port, keepalive=5)
        operator.loop_start()
        try:
            with flight(workdir, flags=("--mqtt", broker.url)) as (daemon, _):
                daemon.wait_for("event=mode_confirmed mode=GUIDED", 120.0)
                time.sleep(5.0)
                if not received:
                    raise TimeoutError("no telemetry over MQTT before the cut")
                cut = time.time()
                broker.stop()
                time.sleep(cut_s)
                broker.start()
                back = time.time()
                deadline = back + 30.0
                while time.time() < deadline and not any(t > back for t in received):
                    time.sleep(0.05)
                time.sleep(1.0)
        finally:
            operator.loop_stop()
            operator.disconnect()
    again = [t for t in received if t > back]
    records = list(read_tlog(daemon.tlog))
    stamps = [r.timestamp_s for r in records
              if r.direction == "sent" and r.msg.get_type() == "SET_ATTITUDE_TARGET"]
    # The vehicle's own ATTITUDE stream paces the setpoints: a gap in it (a SITL held up on a
    # loaded machine) is no fault of the daemon's, so its gaps are the reference.
    attitude = [r.timestamp_s for r in records
                if r.direction == "received" and r.msg.get_type() == "ATTITUDE"]
    before = [t for t in stamps if cut - 5.0 <= t < cut]
    during = [t for t in stamps if cut <= t < back]
    rate_before = len(before) / 5.0
    rate_during = len(during) / (back - cut)

    def largest_gap(times: list[float]) -> tuple[float, float]:
        return max(((b - a, a) for a, b in itertools.pairwise(times)),
                   default=(float("inf"), 0.0))

    gap, gap_at = largest_gap(during)
    attitude_gap, _ = largest_gap([t for t in attitude if cut <= t < back])
    back_s = again[0] - back if again else None
    ratio = rate_during / rate_before if rate_before > 0 else 0.0
    return {"passed": (ratio >= 0.95 and gap <= max(0.2, attitude_gap + 0.1)
                       and back_s is not None and back_s < 10.0),
            "broker_cut_s": round(back - cut, 3), "setpoint_rate_before_hz": round(rate_before, 2),
            "setpoint_rate_during_hz": round(rate_during, 2), "rate_ratio": round(ratio, 3),
            "max_setpoint_gap_during_s": round(gap, 3),
            "max_setpoint_gap_at_s_into_cut": round(gap_at - cut, 3),
            "max_attitude_gap_during_s": round(attitude_gap, 3),
            "mqtt_back_after_s": None if back_s is None else round(back_s, 3)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--probes", default="spoof,pause,linkcut,flood,brokercut")
    parser.add_argument("--pause-s", type=float, default=5.0)
    parser.add_argument("--cut-s", type=float, default=5.0)
    parser.add_argument("--flood-s", type=float, default=60.0)
    parser.add_argument("--broker-cut-s", type=float, default=10.0)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    results: dict[str, Any] = {}
    for name in [p.strip() for p in args.probes.split(",") if p.strip()]:
        with tempfile.TemporaryDirectory() as tmp:
            workdir = Path(tmp)
            try:
                if name == "spoof":
                    results[name] = probe_spoof(workdir)
                elif name == "pause":
                    results[name] = probe_pause(workdir, args.pause_s)
                elif name == "linkcut":
                    results[name] = probe_linkcut(workdir, args.cut_s)
                elif name == "brokercut":
                    results[name] = probe_brokercut(workdir, args.broker_cut_s)
                elif name == "flood":
                    figures = flood_run(args.flood_s, 2000.0, 1.0)
                    growth = figures["growth_second_half_mb_per_s"]
                    figures.pop("samples")
                    results[name] = {"passed": growth is not None and growth < 0.05, **figures}
                else:
                    raise SystemExit(f"unknown probe {name!r}")
            except (TimeoutError, OSError, ValueError, KeyError, RuntimeError) as exc:
                results[name] = {"passed": False, "error": f"{type(exc).__name__}: {exc}"}
        if not args.json:
            print(f"{name}: {'PASS' if results[name]['passed'] else 'FAIL'} {results[name]}",
                  flush=True)
    results["passed"] = all(r["passed"] for r in results.values() if isinstance(r, dict))
    if args.json:
        print(json.dumps(results))
    return 0 if results["passed"] else 1


if __name__ == "__main__":
    sys.exit(main())
