"""Made-up sightings of posts for an obstacle tracker (gcs.behaviours.obstacle_tracks), for
the tracker and web-view tests that need tracks without rendering frames."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence

from gcs.behaviours.obstacle_tracks import FrameObstacle, ObstacleTracker
from vision.messages import InertialSample


def post_patch(time_s: float, range_m: float, bearing_rad: float,
               radius_m: float = 5.0) -> FrameObstacle:
    """The patch of a post of `radius_m` at (range, bearing) in a frame captured at `time_s`:
    its edges at bearing -+ asin(R / range), whole (no edge clipped but the bottom and top,
    the post taller than the view)."""
    half = math.asin(radius_m / range_m)
    return FrameObstacle(time_s, bearing_rad - half, bearing_rad + half, -0.3, 0.5,
                         False, False, True, True, 40.0, round(2e4 * half))


def merged_patch(capture_s: float, posts: Sequence[tuple[float, float]],
                 speed_mps: float = 22.0) -> FrameObstacle:
    """The one patch of posts (range at 0 s, bearing) seen merged at `capture_s`: the first
    post's, widened to the rightmost edge of them all, with their areas summed."""
    patches = [post_patch(capture_s, range_m - speed_mps * capture_s, bearing_rad)
               for range_m, bearing_rad in posts]
    return dataclasses.replace(patches[0], right_rad=max(p.right_rad for p in patches),
                               area_px=sum(p.area_px for p in patches))


def fly_frames(tracker: ObstacleTracker, patches_at: Callable[[float], list[FrameObstacle]],
               steps: int, first_step: int = 0, speed_mps: float = 22.0) -> None:
    """Inertial samples 0.02 s apart, steps `first_step` to `steps`, of a straight flight at
    `speed_mps` to `tracker`, and from 0.4 s on a frame every 0.08 s, captured 0.33 s before
    it arrives, with the patches `patches_at(capture time)`."""
    for k in range(first_step, steps):
        t = 0.02 * k
        tracker.add_inertial(InertialSample(t, speed_mps, 0.0))
        if k % 4 == 0 and t >= 0.4:
            tracker.add_frame(patches_at(t - 0.33))


def fly_past_posts(tracker: ObstacleTracker, posts: Sequence[tuple[float, float, float]],
                   steps: int, speed_mps: float = 22.0) -> None:
    """`fly_frames` with the patch of each post (range at 0 s, bearing, time from which its
    patches arrive) flown towards."""
    fly_frames(tracker, lambda capture: [
        post_patch(capture, range_m - speed_mps * capture, bearing_rad)
        for range_m, bearing_rad, from_s in posts if capture + 0.33 >= from_s - 1e-9],
        steps, speed_mps=speed_mps)
