"""The camera overlay: bearings land on the pinhole column, the red patches the vision finds
are boxed, the result is a JPEG of the frame's size."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from gcs.web.overlay import (
    BearingMark,
    OverlayText,
    column_of_bearing,
    draw_overlay,
    overlay_jpeg,
)

HFOV = math.radians(60.0)


def test_bearing_columns_follow_the_pinhole_model() -> None:
    assert column_of_bearing(0.0, 320, HFOV) == pytest.approx(159.5)
    # tan(b) / tan(hfov/2) of the half width: the image edge at half the field of view.
    assert column_of_bearing(HFOV / 2 - 1e-9, 320, HFOV) == pytest.approx(319.5, abs=1e-3)
    assert column_of_bearing(-HFOV / 2 + 1e-9, 320, HFOV) == pytest.approx(-0.5, abs=1e-3)
    assert column_of_bearing(HFOV / 2 + 0.01, 320, HFOV) is None
    assert column_of_bearing(math.pi / 2, 320, HFOV) is None


def test_overlay_boxes_the_red_patch_and_draws_the_bearing_line() -> None:
    image = np.full((240, 320, 3), 110, np.uint8)
    image[80:200, 60:80] = (0, 0, 230)  # a red column, BGR
    marks = [BearingMark(0.0, 80.0, 6.2, "track1")]
    text = OverlayText("single_obstacle", "in_command", "edge law", "GUIDED")
    out = draw_overlay(image, HFOV, 20, marks, text)
    assert out.shape == image.shape and not np.array_equal(out, image)
    assert np.array_equal(image[100, 200], [110, 110, 110])  # the input is left alone
    green = (out[:, :, 1] > 200) & (out[:, :, 0] < 100) & (out[:, :, 2] < 100)
    assert green[80:200, 58:62].any() and green[80:200, 78:82].any()  # the box's sides
    yellow = (out[:, :, 1] > 200) & (out[:, :, 2] > 200) & (out[:, :, 0] < 60)
    assert yellow[150:240, 159:161].sum() > 50  # the bearing line at the centre column
    jpeg = overlay_jpeg(image, HFOV, 20, marks, text)
    decoded = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
    assert jpeg[:2] == b"\xff\xd8" and decoded.shape == (240, 320, 3)
