"""The truth log: what a Simulation writes reads back as the state it flew."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from sitl.aircraft import KinematicState
from sitl.kinematic import KinematicBatch
from sitl.mission import Mission, NavWaypoint
from sitl.simulation import Simulation
from sitl.truth_log import TRUTH_COLUMNS, TruthLogWriter, read_truth_log
from sitl.wind_sources import SteadyWind


def test_written_rows_read_back_with_empty_fields_as_nan(tmp_path: Path) -> None:
    path = tmp_path / "t.csv"
    with TruthLogWriter(path, ("x_m", "y_m")) as log:
        log.write({"time_s": 0.5, "mode": "AUTO", "north_m": 1.25, "sp_roll_rad": None},
                  [3.0, -4.5])
        log.write({"time_s": 1.0, "mode": "GUIDED", "north_m": math.pi}, [0.0, 1e-12])
    back = read_truth_log(path)
    assert back.mode == ("AUTO", "GUIDED")
    np.testing.assert_allclose(back["time_s"], [0.5, 1.0])
    np.testing.assert_allclose(back["north_m"], [1.25, math.pi], rtol=1e-9)
    np.testing.assert_allclose(back["model_x_m"], [3.0, 0.0])
    assert np.isnan(back["sp_roll_rad"]).all() and np.isnan(back["east_m"]).all()
    assert back.names[: len(TRUTH_COLUMNS)] == ("mode", *[c for c in TRUTH_COLUMNS
                                                          if c != "mode"])[: len(TRUTH_COLUMNS)]


def test_writer_refuses_unknown_columns_and_wrong_state_length(tmp_path: Path) -> None:
    with TruthLogWriter(tmp_path / "t.csv", ("x_m",)) as log:
        with pytest.raises(ValueError, match="unknown columns"):
            log.write({"speed": 1.0}, [0.0])
        with pytest.raises(ValueError, match="model state length"):
            log.write({}, [0.0, 1.0])


def test_reader_refuses_files_that_are_not_truth_logs(tmp_path: Path) -> None:
    other = tmp_path / "other.csv"
    other.write_text("a,b\n1,2\n")
    with pytest.raises(ValueError, match="not a truth log"):
        read_truth_log(other)
    (tmp_path / "empty.csv").write_text("")
    with pytest.raises(ValueError, match="empty"):
        read_truth_log(tmp_path / "empty.csv")


def test_simulation_log_matches_the_state_it_flew(tmp_path: Path) -> None:
    path = tmp_path / "truth.csv"
    body = KinematicBatch(1, altitude_m=90.0, airspeed_mps=14.0)
    sim = Simulation(body, Mission((NavWaypoint(300.0, 100.0, 100.0),)),
                     wind=SteadyWind(-2.0, 1.0), control_period_s=0.05,
                     truth_log=TruthLogWriter(path, body.state_names()), log_every_n_steps=2)
    states: list[tuple[float, KinematicState]] = []
    sim.add_step_hook(lambda t, s: states.append((t, s)))
    sim.run_until(6.0)
    sim.set_mode("GUIDED")
    sim.set_attitude_target(0.3, 0.05)
    sim.run_until(10.0)
    sim.close()
    log = read_truth_log(path)
    logged = states[1::2]
    assert len(log) == len(logged) == 100
    np.testing.assert_allclose(log["time_s"], [t for t, _ in logged])
    np.testing.assert_allclose(log["north_m"], [s.north_m[0] for _, s in logged], rtol=1e-9)
    np.testing.assert_allclose(log["altitude_m"], [s.altitude_m[0] for _, s in logged],
                               rtol=1e-9)
    np.testing.assert_allclose(log["model_airspeed_mps"], log["airspeed_mps"], rtol=1e-9)
    np.testing.assert_allclose(log["wind_n_mps"], -2.0)
    np.testing.assert_allclose(log["time_boot_ms"], np.round(log["time_s"] * 1000.0))
    guided = np.array([m == "GUIDED" for m in log.mode])
    assert guided.sum() == 40 and not guided[:60].any()
    # Active until the fixed GUIDED timeout (3 s) after the setpoint received at 6 s.
    active = guided & (log["time_s"] - 6.0 <= 3.0 + 1e-9)
    np.testing.assert_array_equal(log["guided_active"] == 1, active)
    np.testing.assert_allclose(log["sp_roll_rad"][guided], 0.3)
    np.testing.assert_allclose(log["sp_received_s"][guided], 6.0)
    assert np.isnan(log["sp_roll_rad"][~guided]).all()
    np.testing.assert_allclose(log["cmd_roll_rad"][active], 0.3)
    assert np.isnan(log["cross_track_m"][active]).all()
    assert np.isfinite(log["cross_track_m"][~active]).all()
