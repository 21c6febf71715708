"""`gcs run` against `sitl run` over UDP: its tlog is the whole session (what MAVProxy's
mavlogdump lists, the daemon's own messages included), `gcs replay` needs nothing beside it,
``--steps`` takes a value starting with '-', and the step figures are printed at exit."""

from __future__ import annotations

import subprocess
import time
from pathlib import Path

from flighttest.fly import free_udp_port
from gcs.replay import CONFIG_FILE
from gcs.tlog import read_tlog
from tests.gcs.conftest import PYTHON, ROOT, sitl_process, write_scenario

MAVLOGDUMP = Path(PYTHON).parent / "mavlogdump.py"


def _fly_gcs_run(tmp_path: Path) -> tuple[Path, str]:
    scenario = write_scenario(tmp_path / "s.toml", duration=8.0, last_hold=60.0)
    port = free_udp_port()
    tlog = tmp_path / "run" / "flight.tlog"
    tlog.parent.mkdir()
    gcs = subprocess.Popen(
        [PYTHON, "-m", "gcs", "run", "--connect", f"udpin:127.0.0.1:{port}", "--tlog", str(tlog),
         "--steps", "-20,0,2;15,0,60", "--gcs-start-s", "1.0",
         "--exit-after-link-lost-s", "1.0"],
        cwd=ROOT, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        text=True)
    assert gcs.stderr is not None
    head = []
    deadline = time.monotonic() + 30.0
    while time.monotonic() < deadline and "event=started" not in (head or [""])[-1]:
        head.append(gcs.stderr.readline())
    sitl = sitl_process(scenario, port, tmp_path / "r")
    try:
        out, err = gcs.communicate(timeout=60)
        err = "".join(head) + err
    finally:
        sitl.kill()
        sitl.wait(timeout=10)
        if sitl.stderr is not None:
            sitl.stderr.close()
    assert gcs.returncode == 0, err
    return tlog, out


def test_gcs_run_tlog_holds_the_daemons_own_traffic_and_replays_without_a_config(
        tmp_path: Path) -> None:
    tlog, out = _fly_gcs_run(tmp_path)
    # The step figures at exit: both steps, rise time, overshoot and hold error.
    steps = [line for line in out.splitlines() if line.strip().startswith("step ")]
    assert len(steps) == 2, out
    assert "-20.0 deg" in steps[0] and "+15.0 deg" in steps[1], out
    assert all("rise" in s and "overshoot" in s and "steady-state error" in s for s in steps)

    # MAVProxy's tool lists the ground station's own HEARTBEAT and SET_ATTITUDE_TARGET.
    dump = subprocess.run([PYTHON, str(MAVLOGDUMP), "--show-source", "--types",
                           "HEARTBEAT,SET_ATTITUDE_TARGET,TIMESYNC,PARAM_REQUEST_READ",
                           str(tlog)], capture_output=True, text=True, timeout=60)
    assert dump.returncode == 0, dump.stderr
    own = [line for line in dump.stdout.splitlines() if "srcSystem=255" in line]
    kinds = {line.split()[2] if len(line.split()) > 2 else "" for line in own}
    assert any("HEARTBEAT" in line for line in own), dump.stdout[:2000]
    assert any("SET_ATTITUDE_TARGET" in line for line in own), dump.stdout[:2000]
    assert any("PARAM_REQUEST_READ" in line for line in own), kinds
    assert any("TIMESYNC" in line for line in own), kinds
    sent = {r.msg.get_type() for r in read_tlog(tlog) if r.direction == "sent"}
    assert {"HEARTBEAT", "SET_ATTITUDE_TARGET", "COMMAND_LONG", "PARAM_REQUEST_READ",
            "TIMESYNC"} <= sent, sent

    # The config is beside the tlog: the replay needs nothing else, and is exact.
    assert (tlog.parent / CONFIG_FILE).is_file()
    replay = subprocess.run([PYTHON, "-m", "gcs", "replay", str(tlog)], cwd=ROOT,
                            capture_output=True, text=True, timeout=120)
    assert replay.returncode == 0, replay.stdout + replay.stderr
