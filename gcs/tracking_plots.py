"""Plots of a target-tracking flight for the report folder (seed Fig 4.8b-4.14b).

`plot_orbit`: the aircraft's path over the ground and the target's estimated positions, in
metres north / east of the ground station's local origin (the first position it received).
`plot_image_plane`: where the target sat in the side camera's image over time, column u and
row v against the vehicle clock, and the (u, v) trace inside the frame's outline. Called at
the edge (`gcs fly`, after the flight), never inside the behaviour's tick.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from vision.camera import CameraSpec


def plot_orbit(path: Path, samples: Sequence[Sequence[float]]) -> Path:
    """Aircraft path (time, north, east, target north, target east, ..., tracking flag) as
    the tracking behaviour records it; the tracking stretches in colour, the rest grey."""
    fig, ax = plt.subplots(figsize=(6.5, 6.5))
    if samples:
        data = np.array(samples, dtype=float)
        tracking = data[:, 6] == 1.0
        ax.plot(data[:, 2], data[:, 1], color="0.75", lw=0.8, label="aircraft (searching)")
        ax.plot(np.where(tracking, data[:, 2], np.nan), np.where(tracking, data[:, 1], np.nan),
                color="tab:blue", lw=1.2, label="aircraft (tracking)")
        known = np.isfinite(data[:, 3])
        if np.any(known):
            ax.plot(data[known, 4], data[known, 3], ".", color="tab:red", ms=2,
                    label="target estimate")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, lw=0.3)
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title("orbit over the ground")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_image_plane(path: Path, image_track: Sequence[Sequence[float]],
                     camera: CameraSpec) -> Path:
    """The target's pixel (time, u, v) per detected frame: u and v against time, and the
    trace in the image (v down, as the camera sees it)."""
    fig, (ax_t, ax_uv) = plt.subplots(1, 2, figsize=(11, 4.5))
    w, h = camera.width_px, camera.height_px
    if image_track:
        data = np.array(image_track, dtype=float)
        ax_t.plot(data[:, 0], data[:, 1], ".", ms=2, label="u (column)")
        ax_t.plot(data[:, 0], data[:, 2], ".", ms=2, label="v (row)")
        ax_uv.plot(data[:, 1], data[:, 2], "-", lw=0.5, color="tab:red")
    ax_t.axhline(0, color="k", lw=0.5)
    ax_t.axhline(w - 1, color="tab:blue", lw=0.5, ls="--")
    ax_t.axhline(h - 1, color="tab:orange", lw=0.5, ls="--")
    ax_t.set_xlabel("vehicle time (s)")
    ax_t.set_ylabel("pixel")
    ax_t.legend(fontsize=8)
    ax_t.grid(True, lw=0.3)
    ax_uv.plot([0, w - 1, w - 1, 0, 0], [0, 0, h - 1, h - 1, 0], "k-", lw=0.8)
    ax_uv.set_xlim(-0.05 * w, 1.05 * w)
    ax_uv.set_ylim(1.05 * h, -0.05 * h)
    ax_uv.set_aspect("equal")
    ax_uv.set_xlabel("u (px)")
    ax_uv.set_ylabel("v (px)")
    ax_uv.set_title("target in the image plane")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
