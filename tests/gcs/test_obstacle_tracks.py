"""The obstacle tracker under the faults of the two_obstacles sweep (issue 16): a track that
has gone wrong is started again. Pure: synthetic patches and inertial samples, no flight."""

from __future__ import annotations

import math
from collections.abc import Callable

from gcs.behaviours.obstacle_tracks import FrameObstacle, ObstacleTracker, TrackerConfig
from vision.camera import CameraSpec
from vision.messages import InertialSample

SPEC = CameraSpec(320, 240, math.radians(80.0), 0.0, 0.0)
DELAY_S = 0.33


def _patch(time_s: float, range_m: float, bearing_rad: float, clip: str = "") -> FrameObstacle:
    half = math.asin(5.0 / range_m)
    left, right = bearing_rad - half, bearing_rad + half
    border = 0.5 * SPEC.hfov_rad
    if clip == "left":
        left = -border
    if clip == "right":
        right = border
    return FrameObstacle(time_s, left, right, -0.3, 0.5, clip == "left", clip == "right",
                         True, True, 40.0, round(2e4 * (right - left)))


def _fly(tracker: ObstacleTracker, until_s: float,
         patches: Callable[[float], list[FrameObstacle]]) -> None:
    for k in range(round(until_s / 0.02) + 1):
        t = 0.02 * k
        tracker.add_inertial(InertialSample(t, 22.0, 0.0))
        if k % 4 == 0 and t >= 0.4:
            capture = t - DELAY_S
            tracker.add_frame(patches(capture))


def test_a_track_whose_patches_are_gated_in_a_row_is_started_again_from_them() -> None:
    # Run two_obstacles-007: one patch of three posts in line, its width growing more slowly
    # than a 5 m post's would, so the filter (closing at the ground speed) gated every patch
    # for 1.6 s while the patches, still associated, kept the wrong track alive. Here the
    # patches jump from a post 220 m away to one 140 m away at the same bearing (within the
    # association's size check, far outside the filter's gate).
    tracker = ObstacleTracker(TrackerConfig(object_radius_m=5.0), SPEC)

    def patches(capture: float) -> list[FrameObstacle]:
        rng = (220.0 if capture < 2.0 else 140.0) - 22.0 * capture
        return [_patch(capture, rng, 0.05)]

    _fly(tracker, 2.8, patches)
    tracks = tracker.tracks()
    assert len(tracks) == 1
    assert abs(tracks[0].range_m - (140.0 - 22.0 * 2.8)) < 10.0
    assert tracks[0].track_id == 1
    assert tracker.outcomes["track_reinitialised"] == 1


def test_isolated_gated_patches_keep_the_track() -> None:
    # One outlier patch in every five (never three in a row): the track is kept.
    tracker = ObstacleTracker(TrackerConfig(object_radius_m=5.0), SPEC)
    count = {"k": 0}

    def patches(capture: float) -> list[FrameObstacle]:
        count["k"] += 1
        rng = 200.0 - 22.0 * capture
        return [_patch(capture, 0.6 * rng if count["k"] % 5 == 0 else rng, 0.05)]

    _fly(tracker, 4.0, patches)
    assert [t.track_id for t in tracker.tracks()] == [0]
    assert "track_reinitialised" not in tracker.outcomes
    assert tracker.outcomes.get("gated", 0) >= 5

