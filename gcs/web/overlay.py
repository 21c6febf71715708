"""A received camera frame with what the ground station made of it, as JPEG (the MJPEG stream
of the web view): the segmented red patches (tinted, boxed), a line at the bearing of each
estimate with its range and time to collision, and the behaviour, its command state and its
reason across the top.

Runs in a worker thread (gcs.web.server), never on the event loop: the frame is copied, the
segmentation is the vision's own (`vision.segmentation.segment`, the pipeline's settings) on
the same pixels, so the patches drawn are the ones the pipeline found.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from vision.segmentation import SegmentationConfig, SegmentationMode, segment

JPEG_QUALITY = 75
_GREEN = (60, 220, 60)
_YELLOW = (0, 220, 255)
_WHITE = (255, 255, 255)
_BLACK = (0, 0, 0)


@dataclass(frozen=True)
class OverlayText:
    """What the overlay writes: the behaviour's name, command state and reason, the mode."""

    behaviour: str
    command_state: str
    reason: str
    mode: str | None


@dataclass(frozen=True)
class BearingMark:
    """One estimate as the camera sees it: bearing off the camera axis (rad, right positive),
    range (m) and time to collision (s, None: not closing)."""

    bearing_rad: float
    range_m: float
    ttc_s: float | None
    label: str


def column_of_bearing(bearing_rad: float, width_px: int, hfov_rad: float) -> float | None:
    """Image column (pixel centres, u) of a horizontal bearing off the camera axis for a
    pinhole camera: u = c + f tan(b), f = (w/2) / tan(hfov/2), c = (w - 1)/2; None outside
    the image."""
    if abs(bearing_rad) >= math.pi / 2:
        return None
    focal = (width_px / 2.0) / math.tan(hfov_rad / 2.0)
    u = (width_px - 1) / 2.0 + focal * math.tan(bearing_rad)
    return u if -0.5 <= u <= width_px - 0.5 else None


def _text(img: NDArray[np.uint8], text: str, org: tuple[int, int], scale: float,
          color: tuple[int, int, int]) -> None:
    # On a dark band: readable over sky and ground alike.
    (tw, th), base = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
    x, y = org
    cv2.rectangle(img, (x - 2, y - th - 2), (x + tw + 2, y + base), _BLACK, cv2.FILLED)
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, color, 1, cv2.LINE_AA)


def draw_overlay(image: NDArray[np.uint8], hfov_rad: float, min_area_px: int,
                 marks: Sequence[BearingMark], text: OverlayText) -> NDArray[np.uint8]:
    """A copy of BGR `image` with the overlays of the module docstring."""
    img = image.copy()
    h, w = img.shape[:2]
    scale = max(0.4, min(w / 900.0, 0.8))
    blobs = segment(image, SegmentationConfig(mode=SegmentationMode.TARGET,
                                              min_area_px=min_area_px))
    for blob in blobs:
        uv = np.asarray(blob.pixels_uv, dtype=np.int64)
        if len(uv):
            region = img[uv[:, 1], uv[:, 0]].astype(np.float32)
            img[uv[:, 1], uv[:, 0]] = (0.5 * region + 0.5 * np.array(_GREEN)).astype(np.uint8)
        u, v, bw, bh = blob.bbox_uvwh
        cv2.rectangle(img, (int(u), int(v)), (int(u + bw - 1), int(v + bh - 1)), _GREEN, 1)
        _text(img, f"{blob.area_px} px", (int(u), max(int(v) - 3, 10)), scale * 0.8, _GREEN)
    for mark in marks:
        col = column_of_bearing(mark.bearing_rad, w, hfov_rad)
        if col is None:
            continue
        x = round(col)
        cv2.line(img, (x, int(0.18 * h)), (x, h - 1), _YELLOW, 1, cv2.LINE_AA)
        ttc = "-" if mark.ttc_s is None else f"{mark.ttc_s:.1f} s"
        _text(img, f"{mark.label} {mark.range_m:.0f} m ttc {ttc}",
              (max(min(x + 3, w - 150), 0), int(0.25 * h)), scale * 0.8, _YELLOW)
    state = text.command_state.replace("CommandState.", "")
    line_px = int(34 * scale)
    _text(img, f"{text.behaviour} [{state}] {text.mode or '-'}", (4, line_px), scale, _WHITE)
    if text.reason:
        _text(img, text.reason[:80], (4, 2 * line_px), scale * 0.85, _WHITE)
    return img


def encode_jpeg(image: NDArray[np.uint8], quality: int = JPEG_QUALITY) -> bytes:
    """`image` (BGR) as JPEG bytes; ValueError when OpenCV cannot encode it."""
    ok, data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise ValueError("JPEG encoding failed")
    return bytes(data.tobytes())


def overlay_jpeg(image: NDArray[np.uint8], hfov_rad: float, min_area_px: int,
                 marks: Sequence[BearingMark], text: OverlayText) -> bytes:
    """`draw_overlay` then `encode_jpeg`: what one MJPEG part carries."""
    return encode_jpeg(draw_overlay(image, hfov_rad, min_area_px, marks, text))


def marks_from_estimates(estimates: Sequence[dict[str, Any]],
                         camera_azimuth_rad: float) -> list[BearingMark]:
    """The bearing marks of a vehicle snapshot's estimates (gcs.web.snapshot), off the axis of
    a camera at `camera_azimuth_rad`."""
    out = []
    for e in estimates:
        if e.get("bearing_rad") is None or e.get("range_m") is None:
            continue
        offset = 0.0 if e.get("source") == "ekf" else camera_azimuth_rad
        out.append(BearingMark(float(e["bearing_rad"]) - offset, float(e["range_m"]),
                               e.get("ttc_s"), f"{e.get('source')}{e.get('id')}"))
    return out
