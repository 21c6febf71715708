"""The plain references of bench/sitl_speed.py compute the SITL's own 6-DOF model, so the
speed ratios compare like with like."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from sitl.aircraft import StabilisedCommand
from sitl.airframe import Airframe
from sitl.dynamics import derivative
from sitl.sixdof import SixDofBatch

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))

from plain_sixdof import (
    PlainNumpyBatch,
    PlainRk4Aircraft,
    numpy_derivative,
    plain_derivative,
)

AF = Airframe.aerosonde()


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_plain_derivatives_equal_the_sitl_derivative(seed: int) -> None:
    rng = np.random.default_rng(seed)
    x = rng.normal(size=12) * np.array([50, 50, 20, 3, 2, 2, 0.5, 0.3, 3, 0.5, 0.5, 0.5])
    x[3] += 22.0
    d = np.array([*rng.uniform(-0.3, 0.3, 3), rng.uniform(0.0, 1.0)])
    w, g = rng.normal(size=3) * 4.0, rng.normal(size=3)
    ref = derivative(x[None], d[None], w[None], AF, g[None])[0]
    plain = np.array(plain_derivative(list(x), list(d), list(w), list(g), AF))
    batch = np.array(numpy_derivative([np.array([v]) for v in x], list(d), list(w), list(g),
                                      AF))[:, 0]
    scale = np.maximum(np.abs(ref), 1.0)
    assert np.all(np.abs(plain - ref) <= 1e-9 * scale)
    assert np.all(np.abs(batch - ref) <= 1e-9 * scale)


def test_plain_aircraft_flies_the_sitl_aircraft_s_trajectory() -> None:
    sitl = SixDofBatch(1)
    plain = PlainRk4Aircraft(sitl.airframe, sitl.trim, sitl.gains)
    batch = PlainNumpyBatch(3, sitl.airframe, sitl.trim, sitl.gains, np.zeros(3))
    start = sitl.full_state()[0, :12]
    plain.x = [float(v) for v in start]
    batch.x = list(np.tile(start, (3, 1)).T.copy())
    pitch = float(sitl.trim.state[7])
    wind = [3.0, -2.0, 0.0]
    for k in range(300):
        roll = math.radians(20.0) * math.sin(k / 40.0)
        sitl.step(StabilisedCommand(np.array([roll]), np.array([pitch]), np.array([25.0])),
                  np.array(wind), 0.01)
        plain.step([roll, pitch, 25.0], wind, 0.01)
        batch.step([np.full(3, roll), np.full(3, pitch), np.full(3, 25.0)], wind, 0.01)
    state = sitl.full_state()[0, :12]
    assert np.allclose(plain.x, state, rtol=1e-9, atol=1e-9)
    assert np.allclose(np.array(batch.x)[:, 0], state, rtol=1e-9, atol=1e-9)
