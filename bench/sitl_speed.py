"""Speed of the SITL aircraft models: real-time factor and batch throughput, vs JSBSim.

Figures (headless, one process, single thread, 100 Hz physics):
  rtf_6dof, rtf_kinematic   simulated seconds per wall second, one aircraft, step(0.01)
  rtf_6dof_step50ms         the same with step(0.05) (5 physics substeps a call)
  batch, batch_kinematic    aircraft-seconds simulated per wall second for N = 1..1000
  jsbsim_rtf                JSBSim (bundled 'c172x') stepping one aircraft at 100 Hz
  batch1000_vs_jsbsim_per_aircraft   batch["1000"] / jsbsim_rtf
  cpu_time                  the same figures per CPU second of this process (immune to
                            other processes sharing the cores)
Each figure is the best of --repeats timed runs (the least disturbed on a shared
machine). `--json` prints one JSON object last.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from functools import partial  # noqa: E402

import numpy as np  # noqa: E402

from sitl.aircraft import StabilisedCommand  # noqa: E402
from sitl.kinematic import KinematicBatch  # noqa: E402
from sitl.sixdof import SixDofBatch  # noqa: E402

PHYSICS_DT_S = 0.01
BATCH_SIZES = (1, 10, 100, 1000)


def _best_rate(run: Callable[[], tuple[float, float]], repeats: int) -> tuple[float, float]:
    """Best (wall, CPU-time) rates of the repeats: on a shared machine the fastest run is
    the least disturbed one; the CPU-time rate ignores time spent waiting for a core."""
    rates = [run() for _ in range(repeats)]
    return max(r[0] for r in rates), max(r[1] for r in rates)


def _model_rate(model: str, n: int, sim_s: float, step_s: float) -> tuple[float, float]:
    """Aircraft-seconds per (wall, CPU) second of `n` aircraft of `model` over sim_s."""
    batch: SixDofBatch | KinematicBatch
    if model == "6dof":
        batch = SixDofBatch(n, yaw_rad=np.linspace(-3.0, 3.0, n))
        pitch = float(batch.trim.state[7])
    else:
        batch = KinematicBatch(n, yaw_rad=np.linspace(-3.0, 3.0, n))
        pitch = 0.0
    cmd = StabilisedCommand(np.full(n, math.radians(20.0)), np.full(n, pitch), np.full(n, 25.0))
    wind = np.tile([3.0, -2.0, 0.0], (n, 1))
    steps = max(1, round(sim_s / step_s))
    start, cpu_start = time.perf_counter(), time.process_time()
    for _ in range(steps):
        batch.step(cmd, wind, step_s)
    wall, cpu = time.perf_counter() - start, time.process_time() - cpu_start
    if not np.all(np.isfinite(batch.full_state())):
        raise RuntimeError(f"{model} batch of {n} produced non-finite states")
    simulated = n * steps * step_s
    return simulated / wall, simulated / max(cpu, 1e-9)


def _jsbsim_rate(sim_s: float) -> tuple[float, float]:
    import jsbsim  # deferred: optional bench dependency

    # JSBSim prints a banner on stdout from C++; keep stdout for the figures.
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        fdm = jsbsim.FGFDMExec(None)
        fdm.set_debug_level(0)
    finally:
        os.dup2(saved, 1)
        os.close(devnull)
        os.close(saved)
    if not fdm.load_model("c172x"):
        raise RuntimeError("JSBSim could not load its bundled 'c172x' model")
    fdm.set_dt(PHYSICS_DT_S)
    fdm["ic/h-sl-ft"] = 1000.0
    fdm["ic/vc-kts"] = 100.0
    fdm["ic/psi-true-deg"] = 0.0
    fdm.run_ic()
    fdm["propulsion/set-running"] = -1
    fdm["fcs/throttle-cmd-norm"] = 0.8
    fdm["fcs/mixture-cmd-norm"] = 1.0
    steps = round(sim_s / PHYSICS_DT_S)
    start, cpu_start = time.perf_counter(), time.process_time()
    for _ in range(steps):
        fdm.run()
    wall, cpu = time.perf_counter() - start, time.process_time() - cpu_start
    return steps * PHYSICS_DT_S / wall, steps * PHYSICS_DT_S / max(cpu, 1e-9)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object last")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--scale", type=float, default=1.0,
                        help="multiply every simulated duration (smaller = quicker)")
    args = parser.parse_args(argv)
    if args.repeats < 1 or not args.scale > 0.0:
        parser.error("--repeats must be >= 1 and --scale > 0")
    s, rep = args.scale, args.repeats
    single = {
        "rtf_6dof": _best_rate(partial(_model_rate, "6dof", 1, 30 * s, PHYSICS_DT_S), rep),
        "rtf_6dof_step50ms": _best_rate(partial(_model_rate, "6dof", 1, 30 * s, 0.05), rep),
        "rtf_kinematic": _best_rate(
            partial(_model_rate, "kinematic", 1, 30 * s, PHYSICS_DT_S), rep),
    }
    # Simulated time shrinks with N so each run stays around a second of wall time.
    six_sim = {1: 30.0, 10: 10.0, 100: 4.0, 1000: 1.0}
    kin_sim = {1: 60.0, 10: 30.0, 100: 20.0, 1000: 10.0}
    batch = {str(n): _best_rate(partial(_model_rate, "6dof", n, six_sim[n] * s, PHYSICS_DT_S),
                                rep) for n in BATCH_SIZES}
    batch_kin = {str(n): _best_rate(
        partial(_model_rate, "kinematic", n, kin_sim[n] * s, PHYSICS_DT_S), rep)
        for n in BATCH_SIZES}
    jsb = _best_rate(partial(_jsbsim_rate, 30 * s), rep)
    figures: dict[str, object] = {k: v[0] for k, v in single.items()}
    figures["batch"] = {k: v[0] for k, v in batch.items()}
    figures["batch_kinematic"] = {k: v[0] for k, v in batch_kin.items()}
    figures["jsbsim_rtf"] = jsb[0]
    figures["batch1000_vs_jsbsim_per_aircraft"] = batch["1000"][0] / jsb[0]
    figures["cpu_time"] = {
        **{k: v[1] for k, v in single.items()},
        "batch": {k: v[1] for k, v in batch.items()},
        "jsbsim_rtf": jsb[1],
        "batch1000_vs_jsbsim_per_aircraft": batch["1000"][1] / jsb[1],
    }

    def rounded(value: object) -> object:
        if isinstance(value, dict):
            return {k: rounded(v) for k, v in value.items()}
        return round(float(value), 2) if isinstance(value, float) else value

    rounded_figures = rounded(figures)
    assert isinstance(rounded_figures, dict)
    for key, value in rounded_figures.items():
        print(f"{key:36s} {value}")
    if args.json:
        print(json.dumps(rounded_figures))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
