"""Blob -> BearingMeasurement: bearing, size and rate from rendered frames of a cylinder."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vision.camera import CameraSpec
from vision.geometry import range_from_angular_size
from vision.measurement import bearing_measurement_from_blob
from vision.segmentation import segment

SPEC = CameraSpec(640, 480, math.radians(60.0))


def test_measurement_from_rendered_cylinder_matches_true_bearing_size_and_rate() -> None:
    render = pytest.importorskip("sitl.render")
    world_mod = pytest.importorskip("sitl.world")
    world = world_mod.World(
        obstacles=(world_mod.Cylinder(north_m=60.0, east_m=6.0, radius_m=3.0, height_m=80.0),)
    )
    renderer = render.CameraRenderer(world, SPEC)
    prev = None
    dt = 1 / 30
    for k in range(2):
        pos = np.array([13.0 * dt * k, 0.0, -30.0])
        frame = renderer.render(pos, math.radians(15.0), 0.03, 0.0)
        (blob,) = segment(frame.image_bgr)
        z = bearing_measurement_from_blob(SPEC, blob, k * dt, math.radians(15.0), 0.03, prev)
        d = np.array([60.0, 6.0]) - pos[:2]
        assert z.bearing_rad == pytest.approx(math.atan2(d[1], d[0]), abs=1.0 / SPEC.focal_px)
        assert z.size_rad is not None
        assert range_from_angular_size(3.0, z.size_rad) == pytest.approx(np.hypot(*d), rel=0.05)
        if prev is not None:
            assert z.bearing_rate_radps is not None
            assert abs(z.bearing_rate_radps) < 5 * z.bearing_rate_std_radps
        prev = z


def test_rate_is_absent_without_a_previous_measurement_of_the_same_object() -> None:
    from vision.messages import BearingMeasurement, Blob

    blob = Blob(1, 4, (320.0, 240.0), (319, 239, 2, 2), 319, 320,
                np.array([[319.0, 239.0], [320.0, 239.0], [319.0, 240.0], [320.0, 240.0]]))
    other = BearingMeasurement(0.0, 0.0, 0.01, object_index=1)
    z = bearing_measurement_from_blob(SPEC, blob, 0.1, 0.0, 0.0, previous=other)
    assert z.bearing_rate_radps is None
    assert z.bearing_rad == pytest.approx(0.0, abs=1e-12)
    with pytest.raises(ValueError, match="pixel_noise"):
        bearing_measurement_from_blob(SPEC, blob, 0.1, 0.0, 0.0, pixel_noise_px=0.0)
