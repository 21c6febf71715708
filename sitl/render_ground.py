"""The procedural ground of `sitl.render`: a tileable grass-and-soil texture and its tiled,
pre-filtered levels (fine to coarse) that the renderer warps onto the ground plane.

Split out of `sitl.render` (see its docstring, step 1); pure in (size, seed) and cached.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from vision.frames import FloatArray

UInt8Array = NDArray[np.uint8]

# Ground texture levels, fine to coarse: (downsampling factor of the texture, periods tiled
# across). The coarse levels are pre-filtered (INTER_AREA) and small, so their warps stay
# in cache: a row of far ground jumps across the texture.
_GROUND_LEVELS = ((1, 2), (4, 3), (16, 8), (64, 16))
COARSE_FACTOR = 4
"""The texture size must be a multiple of this (the coarse sky and haze grid)."""
# Relative brightness noise of each texel of every ground texture level.
_GRAIN_STD = 0.07


@functools.lru_cache(maxsize=4)
def ground_texture(size_px: int, seed: int) -> UInt8Array:
    """A tileable BGR texture of grass and soil with fine grain (periodic 1/f noise by FFT).

    Pure in (size, seed) and read-only, so renderers of one scenario share one copy.
    """
    rng = np.random.default_rng(seed)
    freq = np.fft.fftfreq(size_px)
    k = np.hypot(freq[:, None], freq[None, :])
    k[0, 0] = 1.0

    def field(beta: float) -> FloatArray:
        spectrum = np.fft.fft2(rng.standard_normal((size_px, size_px))) / k**beta
        spectrum[0, 0] = 0.0
        x = np.fft.ifft2(spectrum).real
        return np.asarray((x - x.mean()) / (x.std() + 1e-12), dtype=float)

    soil_mix = 1.0 / (1.0 + np.exp(-2.0 * field(2.2)))
    brightness = 1.0 + 0.12 * field(1.3) + _GRAIN_STD * rng.standard_normal((size_px, size_px))
    grass = np.array([55.0, 115.0, 80.0])
    soil = np.array([60.0, 95.0, 125.0])
    bgr = grass * (1.0 - soil_mix[..., None]) + soil * soil_mix[..., None]
    bgr = bgr * brightness[..., None]
    texture: UInt8Array = np.clip(bgr, 0.0, 255.0).astype(np.uint8)
    texture.setflags(write=False)
    return texture


@dataclass(frozen=True)
class GroundLevel:
    texture: UInt8Array  # tiled, read-only
    texel_m: float
    tiles: int
    centre_offset_texels: float  # texel-centre shift, in fine texels, onto the fine grid
    reach_m: float  # least distance from the camera to the edge of the tiles


@functools.lru_cache(maxsize=4)
def ground_levels(size_px: int, seed: int, m_per_px: float) -> tuple[GroundLevel, ...]:
    """The tiled levels of `ground_texture` the renderer warps, fine to coarse.

    cv2 warps fast only inside the source image (BORDER_WRAP is ~8x slower), hence the
    pre-tiling; shared, read-only, by every renderer of one texture.
    """
    texture = ground_texture(size_px, seed)
    rng = np.random.default_rng([seed, 1])
    period_m = size_px * m_per_px
    levels = []
    for factor, tiles in _GROUND_LEVELS:
        tile_px = max(4, size_px // factor)
        if tile_px == size_px:
            tile = texture
        else:
            # Averaging removes the texels' grain; each coarse level gets its own back, so
            # distant ground keeps pixel-scale contrast (as real fields do) instead of
            # fading to a flat colour.
            area = cv2.resize(texture, (tile_px, tile_px), interpolation=cv2.INTER_AREA)
            grain = 1.0 + _GRAIN_STD * rng.standard_normal((tile_px, tile_px, 1))
            tile = np.clip(area * grain, 0.0, 255.0).astype(np.uint8)
        tiled = np.ascontiguousarray(np.tile(tile, (tiles, tiles, 1)))
        tiled.setflags(write=False)
        ratio = size_px / tile_px
        levels.append(GroundLevel(tiled, period_m / tile_px, tiles, 0.5 * (ratio - 1.0),
                                   (0.5 * tiles - 0.5) * period_m))
    return tuple(levels)
