"""The pinhole camera: projection, rays, mounts and validation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from vision.camera import CameraSpec, pixel_ray_ned, project_points_ned


def test_focal_length_from_field_of_view() -> None:
    spec = CameraSpec(width_px=640, height_px=480, hfov_rad=math.radians(90))
    assert math.isclose(spec.focal_px, 320.0)
    assert math.isclose(spec.vfov_rad, 2 * math.atan(240 / 320))


def test_point_ahead_projects_to_principal_point() -> None:
    spec = CameraSpec()
    uv, depth = project_points_ned(
        spec, np.array([[50.0, 0.0, -100.0]]), np.array([0.0, 0.0, -100.0]), 0, 0, 0
    )
    np.testing.assert_allclose(uv[0], spec.principal_point_px, atol=1e-9)
    assert math.isclose(depth[0], 50.0)


def test_point_to_the_right_appears_right_of_centre() -> None:
    spec = CameraSpec()
    uv, _ = project_points_ned(spec, np.array([[50.0, 5.0, 0.0]]), np.zeros(3), 0, 0, 0)
    cx, _ = spec.principal_point_px
    assert math.isclose(uv[0, 0] - cx, spec.focal_px * 5.0 / 50.0)


def test_side_camera_looks_out_of_the_right_wing_and_down() -> None:
    spec = CameraSpec(azimuth_rad=math.pi / 2, depression_rad=math.radians(30))
    h = 100.0
    ground_point = np.array([[0.0, h / math.tan(math.radians(30)), 0.0]])
    uv, depth = project_points_ned(spec, ground_point, np.array([0.0, 0.0, -h]), 0, 0, 0)
    np.testing.assert_allclose(uv[0], spec.principal_point_px, atol=1e-9)
    assert depth[0] > 0


def test_points_behind_the_camera_project_to_nan() -> None:
    uv, depth = project_points_ned(
        CameraSpec(), np.array([[-10.0, 0.0, 0.0]]), np.zeros(3), 0, 0, 0
    )
    assert depth[0] < 0 and np.isnan(uv[0]).all()


@settings(max_examples=60, deadline=None)
@given(
    st.floats(0, 639),
    st.floats(0, 479),
    st.floats(-0.8, 0.8),
    st.floats(-0.4, 0.4),
    st.floats(-3, 3),
    st.floats(-math.pi, math.pi),
    st.floats(-1.0, 1.0),
)
def test_pixel_ray_reprojects_to_the_same_pixel(
    u: float, v: float, roll: float, pitch: float, yaw: float, az: float, dep: float
) -> None:
    spec = CameraSpec(azimuth_rad=az, depression_rad=dep)
    ray = pixel_ray_ned(spec, u, v, roll, pitch, yaw)
    position = np.array([10.0, -5.0, -80.0])
    uv, depth = project_points_ned(spec, position + 37.0 * ray, position, roll, pitch, yaw)
    np.testing.assert_allclose(uv[0], [u, v], atol=1e-6)
    assert depth[0] > 0


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(width_px=1),
        dict(hfov_rad=0.0),
        dict(hfov_rad=math.pi),
        dict(hfov_rad=float("nan")),
        dict(depression_rad=math.pi / 2),
        dict(azimuth_rad=float("inf")),
    ],
)
def test_impossible_camera_is_refused(kwargs: dict[str, float]) -> None:
    with pytest.raises(ValueError):
        CameraSpec(**kwargs)  # type: ignore[arg-type]
