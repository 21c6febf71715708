"""Colour segmentation of camera frames into blobs (seed 3.6 and 4.6).

The seed's ground station "used thresholds to remove all colors other than red, and returned
the location of the largest patch of red" (4.6); for obstacles (3.6) every red patch matters.
Pipeline: BGR -> HSV, threshold (the hue of red wraps around 0, so a colour is a union of
hue intervals), a morphological opening to drop speckle, 8-connected components, and one
`Blob` per component with its centroid, bounding box, area, edge columns and pixels.

Cost. A red object covers a small part of a frame, so `segment` thresholds a quarter of the
pixels (the even-even lattice) first, and thresholds, opens and labels at full resolution
only a window around what it found; only the blobs it returns get their pixel lists. The
result is the whole-frame computation's, pixel for pixel (the argument is in
`_clean_mask_window`; tests/vision/test_segmentation.py checks it against a whole-frame
threshold, opening and labelling on random frames). On the daemon's 640x480 frames of one
red cylinder that is 1.7x less CPU single-threaded and 2.4x with OpenCV's default threads,
whose parallel whole-frame labelling was the largest cost (bench/vision_speed.py).

Frames are OpenCV's uint8 BGR arrays, (H, W, 3). Bad frames (empty, wrong shape or dtype)
are a ValueError; a black or saturated frame is valid and simply has no red in it.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from enum import Enum
from typing import cast

import cv2
import numpy as np
from numpy.typing import NDArray

from vision.frames import FloatArray
from vision.messages import Blob, Detection

UInt8Array = NDArray[np.uint8]


@dataclass(frozen=True)
class ColourThreshold:
    """An HSV colour class: hue intervals (OpenCV hue, 0..179, inclusive) plus S and V ranges."""

    hue_ranges: tuple[tuple[int, int], ...]
    saturation_min: int = 100
    saturation_max: int = 255
    value_min: int = 60
    value_max: int = 255

    def __post_init__(self) -> None:
        if not self.hue_ranges:
            raise ValueError("ColourThreshold needs at least one hue range")
        for lo, hi in self.hue_ranges:
            if not (0 <= lo <= hi <= 179):
                raise ValueError(f"hue range ({lo}, {hi}) must satisfy 0 <= lo <= hi <= 179")
        for lo, hi, name in (
            (self.saturation_min, self.saturation_max, "saturation"),
            (self.value_min, self.value_max, "value"),
        ):
            if not (0 <= lo <= hi <= 255):
                raise ValueError(f"{name} range ({lo}, {hi}) must satisfy 0 <= lo <= hi <= 255")


RED = ColourThreshold(hue_ranges=((0, 10), (170, 179)))
"""Red: hue wraps through 0 in HSV, hence two intervals."""


class SegmentationMode(Enum):
    TARGET = "target"  # the largest patch only (seed 4.6)
    OBSTACLES = "obstacles"  # every patch above the minimum area, left to right (seed 3.6)


@dataclass(frozen=True)
class SegmentationConfig:
    colour: ColourThreshold = field(default_factory=lambda: RED)
    mode: SegmentationMode = SegmentationMode.OBSTACLES
    min_area_px: int = 20
    opening_kernel_px: int = 3  # 0 or 1 disables the opening

    def __post_init__(self) -> None:
        if self.min_area_px < 1:
            raise ValueError(f"min_area_px must be >= 1, got {self.min_area_px}")
        if self.opening_kernel_px < 0:
            raise ValueError(f"opening_kernel_px must be >= 0, got {self.opening_kernel_px}")


def _check_frame(frame_bgr: NDArray[np.generic]) -> None:
    if not isinstance(frame_bgr, np.ndarray):
        raise ValueError(f"frame must be a numpy array, got {type(frame_bgr).__name__}")
    if frame_bgr.ndim != 3 or frame_bgr.shape[2] != 3:
        raise ValueError(f"frame must be (H, W, 3) BGR, got shape {frame_bgr.shape}")
    if frame_bgr.shape[0] == 0 or frame_bgr.shape[1] == 0:
        raise ValueError("frame is empty (zero rows or columns)")
    if frame_bgr.dtype != np.uint8:
        raise ValueError(f"frame must be uint8, got {frame_bgr.dtype}")


def colour_mask(frame_bgr: UInt8Array, colour: ColourThreshold = RED) -> UInt8Array:
    """The 0/255 mask of pixels whose HSV falls inside `colour` (no morphology)."""
    _check_frame(frame_bgr)
    return _colour_mask(frame_bgr, colour)


def _colour_mask(frame_bgr: UInt8Array, colour: ColourThreshold) -> UInt8Array:
    """`colour_mask` of a frame already checked."""
    hsv = cv2.cvtColor(frame_bgr, cv2.COLOR_BGR2HSV)
    mask: UInt8Array | None = None
    for lo, hi in _hsv_bounds(colour):
        # cv2's stubs type every result as a generic array; these are uint8 masks.
        part = cast(UInt8Array, cv2.inRange(hsv, lo, hi))
        mask = part if mask is None else cast(UInt8Array, cv2.bitwise_or(mask, part))
    assert mask is not None
    return mask


@functools.lru_cache(maxsize=32)
def _hsv_bounds(colour: ColourThreshold) -> tuple[tuple[UInt8Array, UInt8Array], ...]:
    """cv2.inRange's (lower, upper) HSV bounds of each hue interval, built once per colour."""
    bounds = []
    for lo, hi in colour.hue_ranges:
        lower = np.array([lo, colour.saturation_min, colour.value_min], dtype=np.uint8)
        upper = np.array([hi, colour.saturation_max, colour.value_max], dtype=np.uint8)
        lower.flags.writeable = upper.flags.writeable = False
        bounds.append((lower, upper))
    return tuple(bounds)


@functools.lru_cache(maxsize=8)
def _opening_kernel(opening_kernel_px: int) -> UInt8Array:
    kernel = np.ones((opening_kernel_px, opening_kernel_px), dtype=np.uint8)
    kernel.flags.writeable = False
    return kernel


def clean_mask(mask: UInt8Array, opening_kernel_px: int) -> UInt8Array:
    """Morphological opening (erode then dilate): removes speckle smaller than the kernel."""
    if opening_kernel_px <= 1:
        return mask
    return cast(UInt8Array, cv2.morphologyEx(mask, cv2.MORPH_OPEN,
                                             _opening_kernel(opening_kernel_px)))


def _clean_mask_window(
    frame_bgr: UInt8Array, cfg: SegmentationConfig
) -> tuple[UInt8Array, int, int]:
    """The cleaned mask (colour_mask + clean_mask) of the frame, as a window (mask, x0, y0)
    outside which the whole-frame cleaned mask is zero; x0 and y0 are even.

    With an opening of kernel k >= 2 every surviving pixel lies in a fully lit k x k square,
    and every such square holds a pixel of the even-even lattice; a surviving pixel is
    within 2(k-1) (Chebyshev) of a lit lattice pixel (k-1 to the square's structuring
    neighbour, k-1 across the square). So a threshold of a quarter of the pixels -- the
    lattice, sampled, not averaged: each sample is exactly the full-resolution pixel --
    bounds where anything can survive. The full-resolution threshold and opening then run
    on that box plus the opening's reach of 2(k-1) (erosion then dilation), which makes the
    window's opening equal to the whole frame's on the box, bit for bit. No opening (k <= 1)
    means a single pixel can survive: then the whole frame is thresholded.
    """
    _check_frame(frame_bgr)
    k = cfg.opening_kernel_px
    rows, cols = frame_bgr.shape[:2]
    if k <= 1:
        return _colour_mask(frame_bgr, cfg.colour), 0, 0
    if rows % 2 == 0 and cols % 2 == 0:
        # Nearest-neighbour halving with fx = fy = 0.5 samples exactly the even-even pixels
        # (source index 2 i), several times faster than numpy's strided copy.
        sampled = cv2.resize(frame_bgr, None, fx=0.5, fy=0.5, interpolation=cv2.INTER_NEAREST)
    else:
        sampled = np.ascontiguousarray(frame_bgr[::2, ::2])
    lattice = _colour_mask(cast(UInt8Array, sampled), cfg.colour)
    lx, ly, lw, lh = cv2.boundingRect(lattice)
    if lw == 0 or lh == 0:
        return np.zeros((0, 0), dtype=np.uint8), 0, 0
    near, reach = 2 * (k - 1), 2 * (k - 1)
    bx0 = max(2 * lx - near, 0) & ~1
    by0 = max(2 * ly - near, 0) & ~1
    bx1 = min(2 * (lx + lw - 1) + near + 1, cols)
    by1 = min(2 * (ly + lh - 1) + near + 1, rows)
    wx0, wy0 = max(bx0 - reach, 0), max(by0 - reach, 0)
    wx1, wy1 = min(bx1 + reach, cols), min(by1 + reach, rows)
    opened = clean_mask(_colour_mask(frame_bgr[wy0:wy1, wx0:wx1], cfg.colour), k)
    return opened[by0 - wy0 : by1 - wy0, bx0 - wx0 : bx1 - wx0], bx0, by0


def _labelled_components(
    mask: UInt8Array, mask_x0: int = 0, mask_y0: int = 0
) -> tuple[int, NDArray[np.int32], NDArray[np.int32], FloatArray, int, int]:
    """Connected components of the foreground bounding box of a mask window placed at
    (mask_x0, mask_y0) (even) in the frame; everything outside the window is background.

    Labelling only the bounding rectangle of the lit pixels gives the same components,
    areas and bounding boxes as labelling the whole frame (everything outside is zero),
    at a fraction of the cost when the red objects cover a small part of the frame. The
    rectangle's origin is rounded down to even frame coordinates so Grana's 2x2 blocks fall
    on the same pixels as in the full frame. Returns (count, labels of the rectangle, stats
    in frame coordinates, centroids in frame coordinates, x0, y0 of the rectangle).
    """
    if mask.size == 0:
        return 1, np.zeros((0, 0), np.int32), np.zeros((1, 5), np.int32), np.zeros((1, 2)), 0, 0
    x, y, w, h = cv2.boundingRect(mask)
    if w == 0 or h == 0:
        return 1, np.zeros((0, 0), np.int32), np.zeros((1, 5), np.int32), np.zeros((1, 2)), 0, 0
    x0, y0 = (mask_x0 + x) & ~1, (mask_y0 + y) & ~1
    roi = mask[y0 - mask_y0 : y + h, x0 - mask_x0 : x + w]
    # Grana's block-based labelling: same labels, about 2x faster than the default here.
    count, labels, raw_stats, centroids = cv2.connectedComponentsWithStatsWithAlgorithm(
        roi, 8, cv2.CV_32S, cv2.CCL_GRANA
    )
    stats: NDArray[np.int32] = np.asarray(raw_stats, dtype=np.int32)
    stats[:, cv2.CC_STAT_LEFT] += x0
    stats[:, cv2.CC_STAT_TOP] += y0
    # Centroid = coordinate sum / area; the sums are exact integers, so recover them from
    # the rectangle's centroids and add the offset before dividing: the same double as a
    # full-frame labelling computes, not one rounded twice.
    areas = stats[:, cv2.CC_STAT_AREA].astype(np.float64)
    sums = np.rint(np.asarray(centroids, dtype=np.float64) * areas[:, None])
    centroids = (sums + np.array([x0, y0], dtype=np.float64) * areas[:, None]) / np.maximum(
        areas, 1.0
    )[:, None]
    return count, np.asarray(labels, dtype=np.int32), stats, centroids, x0, y0


def _blob(
    label: int,
    labels: NDArray[np.int32],
    stats: NDArray[np.int32],
    centroids: FloatArray,
    x0: int,
    y0: int,
) -> Blob:
    x = int(stats[label, cv2.CC_STAT_LEFT])
    y = int(stats[label, cv2.CC_STAT_TOP])
    w = int(stats[label, cv2.CC_STAT_WIDTH])
    h = int(stats[label, cv2.CC_STAT_HEIGHT])
    sub = labels[y - y0 : y - y0 + h, x - x0 : x - x0 + w]
    # findNonZero lists (u, v) in row-major order, the order np.nonzero gives, in one pass.
    # (Not cv2.compare with a Python int: OpenCV's bindings read the int as a 4-vector
    # when the array has 4 or fewer elements.)
    points = cv2.findNonZero(np.equal(sub, label).view(np.uint8))
    pixels: FloatArray = np.asarray(points, dtype=np.int32).reshape(-1, 2).astype(np.float64)
    # Column by column: numpy broadcasts a (2,) offset over (N, 2) rows several times slower.
    pixels[:, 0] += x
    pixels[:, 1] += y
    return Blob(
        label=label,
        area_px=int(stats[label, cv2.CC_STAT_AREA]),
        centroid_uv=(float(centroids[label, 0]), float(centroids[label, 1])),
        bbox_uvwh=(x, y, w, h),
        left_col=x,
        right_col=x + w - 1,
        pixels_uv=pixels,
    )


def _kept_labels(count: int, stats: NDArray[np.int32], centroids: FloatArray,
                 min_area_px: int) -> list[int]:
    """Labels of the components with area >= min_area_px, ordered left to right (ties: by
    centroid column, then label)."""
    kept = [label for label in range(1, count)
            if int(stats[label, cv2.CC_STAT_AREA]) >= min_area_px]
    kept.sort(key=lambda lb: (int(stats[lb, cv2.CC_STAT_LEFT]), float(centroids[lb, 0])))
    return kept


def blobs_from_mask(mask: UInt8Array, min_area_px: int = 1) -> tuple[Blob, ...]:
    """8-connected components of a 0/255 mask with area >= min_area_px, ordered left to right.

    ``Blob.label`` is the component's label in this call's labelling (an identifier within
    the frame, not stable across frames).
    """
    if mask.ndim != 2 or mask.size == 0:
        raise ValueError(f"mask must be a non-empty 2-D array, got shape {mask.shape}")
    count, labels, stats, centroids, x0, y0 = _labelled_components(mask, 0, 0)
    return tuple(_blob(lb, labels, stats, centroids, x0, y0)
                 for lb in _kept_labels(count, stats, centroids, min_area_px))


def segment(frame_bgr: UInt8Array, config: SegmentationConfig | None = None) -> tuple[Blob, ...]:
    """Blobs of the configured colour in a BGR frame.

    OBSTACLES mode: every blob with area >= min_area_px, ordered left to right by left column.
    TARGET mode: at most one blob, the largest (ties: the leftmost). Only that blob's pixel
    list is built (the others' would be thrown away).
    """
    cfg = config or SegmentationConfig()
    window, wx0, wy0 = _clean_mask_window(frame_bgr, cfg)
    count, labels, stats, centroids, x0, y0 = _labelled_components(window, wx0, wy0)
    kept = _kept_labels(count, stats, centroids, cfg.min_area_px)
    if cfg.mode is SegmentationMode.TARGET:
        if not kept:
            return ()
        largest = max(kept, key=lambda lb: (int(stats[lb, cv2.CC_STAT_AREA]),
                                            -int(stats[lb, cv2.CC_STAT_LEFT])))
        return (_blob(largest, labels, stats, centroids, x0, y0),)
    return tuple(_blob(lb, labels, stats, centroids, x0, y0) for lb in kept)


def segmentation_mask(
    frame_bgr: UInt8Array, config: SegmentationConfig | None = None
) -> UInt8Array:
    """The cleaned 0/255 mask the blobs are cut from (for IoU checks and display): equal to
    ``clean_mask(colour_mask(frame, colour), opening_kernel_px)``, computed as `segment` does."""
    cfg = config or SegmentationConfig()
    window, x0, y0 = _clean_mask_window(frame_bgr, cfg)
    mask = np.zeros(frame_bgr.shape[:2], dtype=np.uint8)
    mask[y0 : y0 + window.shape[0], x0 : x0 + window.shape[1]] = window
    return mask


def detect(
    frame_bgr: UInt8Array,
    capture_time_s: float,
    roll_rad: float,
    pitch_rad: float,
    config: SegmentationConfig | None = None,
) -> Detection:
    """The blobs of one frame stamped with its capture time and the attitude at capture."""
    return Detection(capture_time_s, segment(frame_bgr, config), roll_rad, pitch_rad)
