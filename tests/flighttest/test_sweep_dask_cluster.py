"""`gcs sweep --scheduler tcp://HOST:PORT` against a real Dask cluster: a `dask scheduler` and
two `dask worker` processes started here on the loopback interface, as on a campaign's
machines (docs/performance.md, "Past one machine")."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SINGLE = ROOT / "examples" / "single_obstacles.toml"
DASK = Path(sys.executable).parent / "dask"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _stop(proc: subprocess.Popen[bytes]) -> None:
    """End a process this test started and everything it spawned (its own session)."""
    if proc.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)


@contextlib.contextmanager
def _cluster(workers: int) -> Iterator[str]:
    """A scheduler and `workers` single-threaded workers on 127.0.0.1; yields its address."""
    from dask.distributed import Client

    address = f"tcp://127.0.0.1:{_free_port()}"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        [str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])])}
    procs = [subprocess.Popen(
        [str(DASK), "scheduler", "--host", "127.0.0.1", "--port", address.rsplit(":", 1)[1],
         "--no-dashboard"], cwd=ROOT, env=env, start_new_session=True,
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        for _ in range(workers):
            procs.append(subprocess.Popen(
                [str(DASK), "worker", address, "--host", "127.0.0.1", "--nthreads", "1",
                 "--nworkers", "1", "--no-dashboard", "--memory-limit", "0"],
                cwd=ROOT, env=env, start_new_session=True,
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        with Client(address, timeout=60) as client:
            client.wait_for_workers(workers, timeout=90)
            assert len(client.scheduler_info()["workers"]) == workers
        yield address
    finally:
        for proc in reversed(procs):
            _stop(proc)


def _sweep(*extra: str) -> dict[str, object]:
    proc = subprocess.run(
        [sys.executable, "-m", "gcs", "sweep", "--scenario", str(SINGLE), "--runs", "3",
         "--duration", "6", "--json", *extra],
        capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-2000:]
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    assert isinstance(summary, dict)
    return summary


@pytest.mark.skipif(not DASK.exists(), reason="the dask command is not installed")
def test_sweep_on_an_external_scheduler_with_two_workers_gives_the_local_results() -> None:
    with _cluster(workers=2) as address:
        start = time.perf_counter()
        remote = _sweep("--scheduler", address)
        assert time.perf_counter() - start < 300
    local = _sweep("--workers", "0")
    assert remote["runs"] == 3 and remote["errors"] == 0
    # Each run is a pure function of the scenario and its index: where it ran changes
    # nothing but the wall-clock figures.
    wall_clock = {"wall_time_s_mean", "loop_latency_ms_p99_mean"}
    assert {k: v for k, v in remote.items() if k not in wall_clock} == {
        k: v for k, v in local.items() if k not in wall_clock}
