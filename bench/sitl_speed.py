"""Speed of the SITL aircraft models against fair peers, measured side by side in one run.

Figures (headless, one process, single thread, 100 Hz physics unless said):
  rtf_6dof, rtf_kinematic   simulated seconds per wall second, one aircraft, step(0.01)
  rtf_6dof_step50ms         the same with step(0.05) (5 physics substeps a call)
  rtf_plain_rk4             bench/plain_sixdof.py: the same 6-DOF model, inner loops and RK4
                            written in plain Python (the reference of the issue on speed)
  batch, batch_kinematic    aircraft-seconds simulated per wall second for N = 1..1000
  batch_plain_numpy         the plain numpy batch of bench/plain_sixdof.py, N = 1000
  jsbsim_c172p_rtf          JSBSim 'c172p', output disabled, at its default rate (120 Hz)
  jsbsim_c172p_100hz_rtf    the same at 100 Hz
  ratio_6dof_vs_plain_rk4   rtf_6dof / rtf_plain_rk4 (target >= 1.5)
  ratio_batch1000_vs_jsbsim batch["1000"] / jsbsim_c172p_rtf (target >= 10)
  ratio_batch1000_vs_plain_numpy  batch["1000"] / batch_plain_numpy
  cpu_time                  the single-aircraft figures and ratios per CPU second of this
                            process (immune to other processes sharing the cores)
The machine is shared, so every repeat runs each figure once, interleaved, and the figures
are the medians of the repeats; each ratio is the median of the per-repeat ratios (both
sides measured within the same few seconds). JSBSim runs in a temporary folder, so it
writes nothing into the working directory. `--json` prints one JSON object last.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from functools import partial  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))

from plain_sixdof import PlainNumpyBatch, PlainRk4Aircraft  # noqa: E402

from sitl.aircraft import StabilisedCommand  # noqa: E402
from sitl.kinematic import KinematicBatch  # noqa: E402
from sitl.sixdof import SixDofBatch  # noqa: E402

PHYSICS_DT_S = 0.01
BATCH_SIZES = (1, 10, 100, 1000)
ROLL_COMMAND_RAD = math.radians(20.0)
WIND_NED_MPS = (3.0, -2.0, 0.0)

Rate = tuple[float, float]  # (per wall second, per CPU second)


def _timed(simulated_s: float, run: Callable[[], None]) -> Rate:
    start, cpu_start = time.perf_counter(), time.process_time()
    run()
    wall, cpu = time.perf_counter() - start, time.process_time() - cpu_start
    return simulated_s / wall, simulated_s / max(cpu, 1e-9)


def _model_rate(model: str, n: int, sim_s: float, step_s: float) -> Rate:
    """Aircraft-seconds per (wall, CPU) second of `n` aircraft of `model` over sim_s."""
    batch: SixDofBatch | KinematicBatch
    if model == "6dof":
        batch = SixDofBatch(n, yaw_rad=np.linspace(-3.0, 3.0, n))
        pitch = float(batch.trim.state[7])
    else:
        batch = KinematicBatch(n, yaw_rad=np.linspace(-3.0, 3.0, n))
        pitch = 0.0
    cmd = StabilisedCommand(np.full(n, ROLL_COMMAND_RAD), np.full(n, pitch), np.full(n, 25.0))
    wind = np.tile(WIND_NED_MPS, (n, 1))
    steps = max(1, round(sim_s / step_s))

    def run() -> None:
        for _ in range(steps):
            batch.step(cmd, wind, step_s)

    rate = _timed(n * steps * step_s, run)
    if not np.all(np.isfinite(batch.full_state())):
        raise RuntimeError(f"{model} batch of {n} produced non-finite states")
    return rate


def _plain_rate(n: int, sim_s: float) -> Rate:
    """Aircraft-seconds per second of the plain references (n == 1: plain Python)."""
    ref = SixDofBatch(1)
    pitch = float(ref.trim.state[7])
    wind = list(WIND_NED_MPS)
    steps = max(1, round(sim_s / PHYSICS_DT_S))
    plain: PlainRk4Aircraft
    if n == 1:
        plain = PlainRk4Aircraft(ref.airframe, ref.trim, ref.gains)
        command: list = [ROLL_COMMAND_RAD, pitch, 25.0]
    else:
        plain = PlainNumpyBatch(n, ref.airframe, ref.trim, ref.gains,
                                np.linspace(-3.0, 3.0, n))
        command = [np.full(n, ROLL_COMMAND_RAD), np.full(n, pitch), np.full(n, 25.0)]

    def run() -> None:
        for _ in range(steps):
            plain.step(command, wind, PHYSICS_DT_S)

    rate = _timed(n * steps * PHYSICS_DT_S, run)
    if not np.all(np.isfinite(np.asarray(plain.x, dtype=float))):
        raise RuntimeError("the plain reference produced non-finite states")
    return rate


def _jsbsim_rate(sim_s: float, dt_s: float | None) -> Rate:
    """JSBSim c172p, output off, in a temporary folder; dt None = JSBSim's default rate."""
    import jsbsim  # deferred: optional bench dependency

    cwd = os.getcwd()
    with tempfile.TemporaryDirectory(prefix="jsbsim-bench-") as tmp:
        os.chdir(tmp)
        # JSBSim prints a banner on stdout from C++; keep stdout for the figures.
        saved = os.dup(1)
        devnull = os.open(os.devnull, os.O_WRONLY)
        try:
            os.dup2(devnull, 1)
            fdm = jsbsim.FGFDMExec(None)
            fdm.set_debug_level(0)
            if not fdm.load_model("c172p"):
                raise RuntimeError("JSBSim could not load its bundled 'c172p' model")
            fdm.disable_output()
            if dt_s is not None:
                fdm.set_dt(dt_s)
            fdm["ic/h-sl-ft"] = 1000.0
            fdm["ic/vc-kts"] = 100.0
            fdm["ic/psi-true-deg"] = 0.0
            fdm.run_ic()
            fdm["propulsion/set-running"] = -1
            fdm["fcs/throttle-cmd-norm"] = 0.8
            fdm["fcs/mixture-cmd-norm"] = 1.0
            step = fdm.get_delta_t()
            steps = round(sim_s / step)

            def run() -> None:
                for _ in range(steps):
                    fdm.run()

            rate = _timed(steps * step, run)
        finally:
            os.dup2(saved, 1)
            os.close(devnull)
            os.close(saved)
            os.chdir(cwd)
        written = os.listdir(tmp)
    if written:
        raise RuntimeError(f"JSBSim wrote {written} with its output disabled")
    return rate


def measure(scale: float, repeats: int) -> dict[str, object]:
    """Every figure, its repeats interleaved; medians of the repeats (module docstring)."""
    s = scale
    six_sim = {1: 30.0, 10: 10.0, 100: 4.0, 1000: 1.0}
    kin_sim = {1: 60.0, 10: 30.0, 100: 20.0, 1000: 10.0}
    jobs: dict[str, Callable[[], Rate]] = {
        "rtf_6dof": partial(_model_rate, "6dof", 1, 30 * s, PHYSICS_DT_S),
        "rtf_plain_rk4": partial(_plain_rate, 1, 30 * s),
        "rtf_6dof_step50ms": partial(_model_rate, "6dof", 1, 30 * s, 0.05),
        "rtf_kinematic": partial(_model_rate, "kinematic", 1, 30 * s, PHYSICS_DT_S),
        "jsbsim_c172p_rtf": partial(_jsbsim_rate, 30 * s, None),
        "jsbsim_c172p_100hz_rtf": partial(_jsbsim_rate, 30 * s, PHYSICS_DT_S),
        "batch_plain_numpy": partial(_plain_rate, 1000, 1.0 * s),
    }
    for n in BATCH_SIZES:
        jobs[f"batch/{n}"] = partial(_model_rate, "6dof", n, six_sim[n] * s, PHYSICS_DT_S)
        jobs[f"batch_kinematic/{n}"] = partial(_model_rate, "kinematic", n, kin_sim[n] * s,
                                               PHYSICS_DT_S)
    runs: dict[str, list[Rate]] = {k: [] for k in jobs}
    for _ in range(repeats):
        for key, job in jobs.items():
            runs[key].append(job())

    def med(key: str, cpu: bool = False) -> float:
        return statistics.median(r[1 if cpu else 0] for r in runs[key])

    def ratio(a: str, b: str, cpu: bool = False) -> float:
        i = 1 if cpu else 0
        return statistics.median(x[i] / y[i] for x, y in zip(runs[a], runs[b], strict=True))

    figures: dict[str, object] = {k: med(k) for k in (
        "rtf_6dof", "rtf_plain_rk4", "rtf_6dof_step50ms", "rtf_kinematic")}
    figures["batch"] = {str(n): med(f"batch/{n}") for n in BATCH_SIZES}
    figures["batch_kinematic"] = {str(n): med(f"batch_kinematic/{n}") for n in BATCH_SIZES}
    figures["batch_plain_numpy"] = med("batch_plain_numpy")
    figures["jsbsim_c172p_rtf"] = med("jsbsim_c172p_rtf")
    figures["jsbsim_c172p_100hz_rtf"] = med("jsbsim_c172p_100hz_rtf")
    figures["ratio_6dof_vs_plain_rk4"] = ratio("rtf_6dof", "rtf_plain_rk4")
    figures["ratio_batch1000_vs_jsbsim"] = ratio("batch/1000", "jsbsim_c172p_rtf")
    figures["ratio_batch1000_vs_jsbsim_100hz"] = ratio("batch/1000", "jsbsim_c172p_100hz_rtf")
    figures["ratio_batch1000_vs_plain_numpy"] = ratio("batch/1000", "batch_plain_numpy")
    figures["cpu_time"] = {
        "rtf_6dof": med("rtf_6dof", True), "rtf_plain_rk4": med("rtf_plain_rk4", True),
        "batch_1000": med("batch/1000", True),
        "jsbsim_c172p_rtf": med("jsbsim_c172p_rtf", True),
        "ratio_6dof_vs_plain_rk4": ratio("rtf_6dof", "rtf_plain_rk4", True),
        "ratio_batch1000_vs_jsbsim": ratio("batch/1000", "jsbsim_c172p_rtf", True),
    }
    figures["repeats"] = repeats
    return figures


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object last")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--scale", type=float, default=1.0,
                        help="multiply every simulated duration (smaller = quicker)")
    args = parser.parse_args(argv)
    if args.repeats < 1 or not args.scale > 0.0:
        parser.error("--repeats must be >= 1 and --scale > 0")
    figures = measure(args.scale, args.repeats)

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
