"""Camera frames to tracked obstacles: segmentation, exact edge angles, one OOSM-EKF per object.

This is the vision front end the avoidance behaviours (`gcs.behaviours.avoidance`) share.

1. `frame_obstacles`: every red patch of a frame (seed 3.6: "every red patch matters"), with
   its left/right edge bearings and top/bottom elevations from the exact pixel rays (roll and
   pitch removed, `vision.geometry.bearing_elevation_from_pixels`, seed eq 3.28-3.29 with the
   erratum), and flags for the edges cut by the image border (a clipped edge's angle is the
   border's, not the obstacle's).
2. `ObstacleTracker`: one `vision.oosm.OosmEkf` per obstacle (seed 3.4.1, Alg. 4), fed with
   the inertial samples of the telemetry and with each patch at its capture time, so the
   0.33 s video delay is compensated exactly. Range is observable from the angular size of a
   cylinder of known radius (`object_radius_m`, the red cloth columns of the seed's flights),
   and with `foot_range` from the depression of its foot below the horizontal, which two
   posts merged into one patch do not fake (their patch is as wide as both; its lowest
   point is the nearer post's foot);
   a patch with one side clipped is not a size measurement and starts no track; with
   `edge_after_s` set, after that long without a whole patch its visible edge is fused as an
   edge bearing, eta -+ asin(R / rho), at its capture time (the track keeps a post passed
   close abeam, cut by the border); else the track coasts on its prediction. Patches are
   associated with tracks by the track's bearing history at the patch's capture time.
   Vertical extent (top and bottom altitude of the obstacle) comes from the elevations of
   unclipped top/bottom edges and the range; a clipped top is unbounded (the obstacle is
   taken to reach up out of view).

Everything here is pure: no clock, no I/O; times are the vehicle's (time_boot_ms / 1000).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from vision.camera import CameraSpec
from vision.frames import FloatArray, wrap_pi
from vision.geometry import bearing_elevation_from_pixels
from vision.messages import BearingMeasurement, Blob, InertialSample, RangeBearingEstimate
from vision.oosm import OosmConfig, OosmEkf, Outcome
from vision.range_bearing_ekf import RangeBearingEkf, RelativeModel
from vision.segmentation import SegmentationConfig, SegmentationMode, segment


@dataclass(frozen=True)
class FrameObstacle:
    """One red patch of one frame: its extreme angles at capture, clipped flags, own altitude.

    Bearings are horizontal, from the camera's azimuth, positive right; elevations are above
    the horizontal. altitude_m is the aircraft's altitude above home at capture.
    foot_bearing_rad: the mean bearing of the patch's lowest pixels (within a pixel of its
    bottom): where its nearest standing object meets the ground (None: not measured).
    """

    capture_time_s: float
    left_rad: float
    right_rad: float
    bottom_elevation_rad: float
    top_elevation_rad: float
    left_clipped: bool
    right_clipped: bool
    bottom_clipped: bool
    top_clipped: bool
    altitude_m: float
    area_px: int
    foot_bearing_rad: float | None = None

    def __post_init__(self) -> None:
        for name in ("capture_time_s", "left_rad", "right_rad", "bottom_elevation_rad",
                     "top_elevation_rad", "altitude_m"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"FrameObstacle.{name} must be finite, got {getattr(self, name)}")
        if self.right_rad < self.left_rad:
            raise ValueError("FrameObstacle needs left_rad <= right_rad")

    @property
    def fills_width(self) -> bool:
        """Both side edges cut by the image border: no edge can be held."""
        return self.left_clipped and self.right_clipped

    @property
    def upright(self) -> bool:
        """Taller than wide, or cut at the top or bottom: may be a standing cylinder. A wide,
        short patch (a deck, a far wall) is not, and its angular size gives no range."""
        if self.top_clipped or self.bottom_clipped:
            return True
        return not self.wider_than_tall

    @property
    def wider_than_tall(self) -> bool:
        """Its elevation span (roll removed) is less than its bearing span."""
        return self.top_elevation_rad - self.bottom_elevation_rad < self.right_rad - self.left_rad

    @property
    def mid_rad(self) -> float:
        return 0.5 * (self.left_rad + self.right_rad)


def blob_obstacle(spec: CameraSpec, blob: Blob, capture_time_s: float, roll_rad: float,
                  pitch_rad: float, altitude_m: float) -> FrameObstacle:
    """The `FrameObstacle` of one segmented blob (exact rays of its lit pixel centres)."""
    bearings, elevations = bearing_elevation_from_pixels(spec, blob.pixels_uv, roll_rad,
                                                         pitch_rad)
    # The extreme lit pixel centres: the renderer fills faces about half a pixel wider than
    # the silhouette (sitl.render), so no half-pixel correction is added here.
    half_px = 0.0
    x, y, w, h = blob.bbox_uvwh
    lowest = float(np.min(elevations))
    foot = bearings[elevations <= lowest + 1.0 / spec.focal_px]
    return FrameObstacle(
        capture_time_s=capture_time_s,
        left_rad=float(np.min(bearings)) - half_px,
        right_rad=float(np.max(bearings)) + half_px,
        bottom_elevation_rad=lowest - half_px,
        top_elevation_rad=float(np.max(elevations)) + half_px,
        left_clipped=x <= 0,
        right_clipped=x + w >= spec.width_px,
        top_clipped=y <= 0,
        bottom_clipped=y + h >= spec.height_px,
        altitude_m=altitude_m,
        area_px=blob.area_px,
        foot_bearing_rad=float(np.mean(foot)),
    )


def frame_obstacles(spec: CameraSpec, image_bgr: np.ndarray, capture_time_s: float,
                    roll_rad: float, pitch_rad: float, altitude_m: float,
                    min_area_px: int = 20) -> list[FrameObstacle]:
    """Every red patch of a BGR frame of at least min_area_px as a `FrameObstacle`, left
    to right. The area is judged after the fragments at one bearing are joined
    (`merge_fragments`): a far post, a few pixels wide and tilted across the rows by the
    bank, breaks under the segmentation's opening into pieces smaller than min_area_px,
    and dropping them one by one cut the post short of its foot (single_obstacles seed-1
    run 047: a post 519 m out in a 33 deg bank kept its top half, its bottom at 0.07 deg
    below the horizontal instead of 4.5 deg, and its foot put it 34 km away).

    ValueError when the frame's size is not the camera's (a mismatched [vision] table).
    """
    h, w = image_bgr.shape[:2]
    if (w, h) != (spec.width_px, spec.height_px):
        raise ValueError(f"frame is {w}x{h}, the avoidance camera is "
                         f"{spec.width_px}x{spec.height_px}")
    config = SegmentationConfig(mode=SegmentationMode.OBSTACLES, min_area_px=1)
    merged = merge_fragments([blob_obstacle(spec, b, capture_time_s, roll_rad, pitch_rad,
                                            altitude_m) for b in segment(image_bgr, config)],
                             2.0 / spec.focal_px)
    return [ob for ob in merged if ob.area_px >= min_area_px]


def merge_fragments(obstacles: list[FrameObstacle], tolerance_rad: float
                    ) -> list[FrameObstacle]:
    """Patches of one frame whose bearing spans overlap (within tolerance_rad) joined into one.

    A far post under pixel noise segments into several short patches stacked at one bearing;
    each would start its own track, with a range from its own (wrong) width, and the tracker
    would then hold several estimates of one post. Patches at one bearing are one obstacle
    to the lateral laws (a nearer post hides the farther one anyway), so their union is kept:
    extreme angles, clipped flags or-ed, areas summed, and the foot of the one reaching
    lowest (the nearer post's).
    """
    out: list[FrameObstacle] = []
    for ob in sorted(obstacles, key=lambda o: o.left_rad):
        if out and ob.left_rad <= out[-1].right_rad + tolerance_rad:
            a = out[-1]
            low = a if a.bottom_elevation_rad <= ob.bottom_elevation_rad else ob
            out[-1] = FrameObstacle(
                a.capture_time_s, min(a.left_rad, ob.left_rad), max(a.right_rad, ob.right_rad),
                min(a.bottom_elevation_rad, ob.bottom_elevation_rad),
                max(a.top_elevation_rad, ob.top_elevation_rad),
                a.left_clipped or ob.left_clipped, a.right_clipped or ob.right_clipped,
                a.bottom_clipped or ob.bottom_clipped, a.top_clipped or ob.top_clipped,
                a.altitude_m, a.area_px + ob.area_px, low.foot_bearing_rad)
        else:
            out.append(ob)
    return out


@dataclass(frozen=True)
class TrackerConfig:
    """Tracker settings.

    object_radius_m: radius of the obstacles (cylinders) whose angular size gives range.
    gate_rad: a patch joins a track whose bearing at capture lies within its half width plus
    this. drop_after_s: a track unseen this long is dropped. history_s: inertial samples kept
    for starting a new track's filter at a late patch's capture time (> the video delay).
    out_of_view_drop_s: a track whose whole obstacle is predicted outside the view (both
    edges beyond the half field of view plus gate_rad) and unseen this long is dropped (a
    passed post: its prediction only drifts, and no frame can correct it); None: never.
    edge_after_s: the visible edge of a patch cut by the border is fused once the track has
    had no whole patch for this long (past lost_after_s the filter would lose a post still
    in view); None: never. Both are off by default: measured on the single_obstacles bench
    (docs/avoidance-laws.md, session 6) they keep sweep run 022's post tracked (2.76 ->
    4.09 m) but move other marginal passes by tenths of a metre, one of them under 4 m.
    cut_wide_is_post: a patch wider than tall but cut at the top or bottom may be a post
    (`FrameObstacle.upright`). False where a deck crosses the path (``avoid_3d``): banked, the
    image's corners cut the deck's tilted band at the top or bottom, and its 30-60 deg of
    width, taken for a 5 m post's, put a post 8-10 m ahead (underpass sweep run 000).
    foot_range: the obstacles stand on flat ground at the home altitude, so a whole patch
    whose bottom is in view measures range by its foot's depression below the horizontal
    (`_foot`), with foot_attitude_std_rad for the attitude's error beside the pixel noise.
    A patch wider than one post at its foot's range holds more than one post (two posts
    nearly in line segment as one patch): its width is not fused, and its bearing is its
    foot's, the nearer post's (`_measurement`). False where an obstacle may stand off the
    ground (a deck), whose bottom edge is not a foot.
    """

    object_radius_m: float = 5.0
    gate_rad: float = math.radians(6.0)
    drop_after_s: float = 3.0
    history_s: float = 2.0
    pixel_noise_px: float = 1.0
    lost_after_s: float = 2.0
    out_of_view_drop_s: float | None = None
    edge_after_s: float | None = None
    cut_wide_is_post: bool = True
    foot_range: bool = False
    foot_attitude_std_rad: float = math.radians(0.3)

    def __post_init__(self) -> None:
        for name in ("object_radius_m", "gate_rad", "drop_after_s", "history_s",
                     "pixel_noise_px", "lost_after_s", "out_of_view_drop_s", "edge_after_s",
                     "foot_attitude_std_rad"):
            value = getattr(self, name)
            if value is None and name in ("out_of_view_drop_s", "edge_after_s"):
                continue
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"TrackerConfig.{name} must be finite and > 0, got {value}")


@dataclass(frozen=True)
class TrackedObstacle:
    """A tracked obstacle now: centre range and bearing (OOSM-EKF), radius and what was seen.

    bearing_rad is heading-relative (the forward camera's azimuth is 0). top_altitude_m /
    bottom_altitude_m: the obstacle's vertical extent above home (inf / -inf: unbounded).
    last_seen_s: capture time of the newest patch; last: that patch.
    """

    track_id: int
    time_s: float
    range_m: float
    bearing_rad: float
    radius_m: float
    range_std_m: float
    last_seen_s: float
    last: FrameObstacle
    top_altitude_m: float
    bottom_altitude_m: float
    bearing_std_rad: float = math.inf

    @property
    def tangent_range_m(self) -> float:
        """rho_hat = sqrt(rho^2 - R^2) (seed Fig 3.3), floored at 1 m inside the obstacle."""
        return math.sqrt(max(self.range_m**2 - self.radius_m**2, 1.0))

    @property
    def half_angle_rad(self) -> float:
        """asin(R / rho): half the angle the cylinder subtends (pi/2 inside it)."""
        return math.asin(min(self.radius_m / self.range_m, 1.0))

    @property
    def left_edge_rad(self) -> float:
        return wrap_pi(self.bearing_rad - self.half_angle_rad)

    @property
    def right_edge_rad(self) -> float:
        return wrap_pi(self.bearing_rad + self.half_angle_rad)


@dataclass
class _Track:
    track_id: int
    filter: OosmEkf
    last: FrameObstacle
    last_seen_s: float
    top_altitude_m: float = math.inf
    bottom_altitude_m: float = -math.inf
    whole_seen_s: float = -math.inf  # capture time of the newest whole (sized) patch
    feet_gated: int = 0  # patches with a foot gated in a row
    # (time_s, bearing_rad, range_m, range_std_m) of the estimate at every inertial sample
    bearing_history: deque[tuple[float, float, float, float]] = field(
        default_factory=lambda: deque(maxlen=64))

    def bearing_at(self, time_s: float) -> float | None:
        if not self.bearing_history:
            return None
        best = min(self.bearing_history, key=lambda tb: abs(tb[0] - time_s))
        return best[1]

    def range_at(self, time_s: float) -> float | None:
        if not self.bearing_history:
            return None
        return min(self.bearing_history, key=lambda tb: abs(tb[0] - time_s))[2]

    def range_std_at(self, time_s: float) -> float | None:
        if not self.bearing_history:
            return None
        return min(self.bearing_history, key=lambda tb: abs(tb[0] - time_s))[3]

    def record(self, est: RangeBearingEstimate) -> None:
        """Add the filter's estimate now to the history the laws look up by time."""
        self.bearing_history.append((est.time_s, est.bearing_rad, est.range_m, est.range_std_m))

    def seen(self, ob: FrameObstacle) -> None:
        """The track's post was in frame `ob` (frames may arrive out of capture order)."""
        self.last = ob
        self.last_seen_s = max(self.last_seen_s, ob.capture_time_s)


class ObstacleTracker:
    """Tracks of the obstacles in view (module docstring); pure, on the vehicle clock."""

    def __init__(self, config: TrackerConfig, spec: CameraSpec) -> None:
        self.config = config
        self.spec = spec
        self._pixel_rad = config.pixel_noise_px / spec.focal_px
        self._samples: deque[InertialSample] = deque()
        self._tracks: list[_Track] = []
        self._next_id = 0
        self.outcomes: dict[str, int] = {}

    def _count(self, outcome: Outcome | str) -> None:
        key = outcome.value if isinstance(outcome, Outcome) else outcome
        self.outcomes[key] = self.outcomes.get(key, 0) + 1

    def add_inertial(self, sample: InertialSample) -> None:
        """The newest inertial sample (ignored unless strictly newer than the last one)."""
        if self._samples and sample.time_s <= self._samples[-1].time_s:
            return
        self._samples.append(sample)
        while self._samples and self._samples[0].time_s < sample.time_s - self.config.history_s:
            self._samples.popleft()
        for track in list(self._tracks):
            track.filter.add_inertial(sample)
            est = track.filter.estimate()
            unseen_s = sample.time_s - track.last_seen_s
            if est is None or unseen_s > self.config.drop_after_s:
                self._tracks.remove(track)
                self._count("track_dropped")
                continue
            drop_s = self.config.out_of_view_drop_s
            if drop_s is not None and unseen_s > drop_s and self._out_of_view(est.range_m,
                                                                            est.bearing_rad):
                self._tracks.remove(track)
                self._count("track_left_view")
                continue
            track.record(est)

    def _out_of_view(self, range_m: float, bearing_rad: float) -> bool:
        """The whole cylinder (centre +- asin(R / rho)) beyond the half view plus gate_rad."""
        half = math.asin(min(self.config.object_radius_m / max(range_m, 1e-6), 1.0))
        return (abs(wrap_pi(bearing_rad)) - half
                > 0.5 * self.spec.hfov_rad + self.config.gate_rad)

    def add_frame(self, obstacles: list[FrameObstacle]) -> None:
        """The patches of one frame (all with the same capture time)."""
        claimed: set[int] = set()
        # Whole patches claim their tracks first: a patch cut by the border is associated
        # by its visible span and the gate, loosely, and would take a track whose own whole
        # patch is in the frame beside it (two_obstacles sweep run 082: a near post cut by
        # the border took the far post's track, whose patch then started a second track on
        # the far post, and the near one went untracked and unseen by the laws).
        for ob in sorted(obstacles, key=lambda o: (o.left_clipped or o.right_clipped,
                                                   -o.area_px)):
            spanned = self._spanned_tracks(ob)
            has_foot = self._foot(ob) is not None
            if (not (ob.left_clipped or ob.right_clipped) and not has_foot
                    and len(spanned) >= 2
                    and all(self._wider_than_its_post(t, ob) for t in spanned)):
                # Two tracked posts seen as one whole patch with no foot to tell the nearer,
                # wider than either: its width is both posts', a range far too short for
                # either, and it would start a phantom beside them (two_obstacles sweep run
                # 012). A near post in front of a far one's bearing is as wide as its own
                # track says, and goes to that track as usual. The outer edges are still the
                # outer posts' own (`_merged_edge`); the rest is not fused. Unfused, both
                # tracks would be lost while the patch lasts, and the phantom started then
                # (run 075).
                fused = False
                for held in spanned:
                    sign = self._merged_edge(held, ob)
                    if sign != 0 and held.track_id not in claimed:
                        claimed.add(held.track_id)
                        self._fuse_merged_edge(held, ob, sign)
                        fused = True
                if not fused:
                    self._count("merged_tracks_not_fused")
                continue
            track = self._associate(ob, claimed)
            if track is not None:
                claimed.add(track.track_id)
                self._update(track, ob)
            elif not (ob.left_clipped or ob.right_clipped) and self._post_shaped(ob):
                new = self._start(ob)
                if new is not None:
                    claimed.add(new.track_id)
                    if has_foot:
                        self._drop_replaced(new, ob, claimed)

    def _drop_replaced(self, new: _Track, ob: FrameObstacle, claimed: set[int]) -> None:
        """Drop the unclaimed tracks inside the span of a patch that started `new` on its
        foot: the patch is their post's, whose foot their range did not fit. A track started
        on a merged width, before any foot was in view, holds a range a foot refuses
        (two_obstacles sweep run 036: 77 m where the foot said 87-91 m); kept, it coasts
        beside the new track, a phantom until it is lost."""
        for track in self._spanned_tracks(ob):
            if track is not new and track.track_id not in claimed:
                self._tracks.remove(track)
                self._count("track_replaced_by_foot")

    def _spanned_tracks(self, ob: FrameObstacle) -> list[_Track]:
        """The tracks whose bearings at the patch's capture lie between its edges."""
        out = []
        for track in self._tracks:
            bearing = track.bearing_at(ob.capture_time_s)
            if bearing is not None and ob.left_rad <= bearing <= ob.right_rad:
                out.append(track)
        return out

    def _associate(self, ob: FrameObstacle, claimed: set[int]) -> _Track | None:
        best: tuple[float, _Track] | None = None
        half = 0.5 * (ob.right_rad - ob.left_rad)
        for track in self._tracks:
            if track.track_id in claimed:
                continue
            bearing = track.bearing_at(ob.capture_time_s)
            if bearing is None:
                continue
            # A clipped patch's middle is not the obstacle's: compare with its visible span.
            if ob.left_rad - self.config.gate_rad <= bearing <= ob.right_rad + self.config.gate_rad:
                miss = 0.0 if (ob.left_clipped or ob.right_clipped) else abs(bearing - ob.mid_rad)
            else:
                miss = abs(bearing - ob.mid_rad)
                if miss > half + self.config.gate_rad:
                    continue
            if not self._size_fits(track, ob):
                continue
            if best is None or miss < best[0]:
                best = (miss, track)
        return None if best is None else best[1]

    def _post_shaped(self, ob: FrameObstacle) -> bool:
        """The patch may be a post (`TrackerConfig.cut_wide_is_post`)."""
        return ob.upright if self.config.cut_wide_is_post else not ob.wider_than_tall

    def _size_fits(self, track: _Track, ob: FrameObstacle) -> bool:
        """An unclipped patch's angular width is within half of the larger of it and the
        track's predicted 2 asin(R / rho) at capture, plus 3 pixels of noise: a near post
        lined up behind (or in front of) a far one, at the same bearing, is another
        obstacle, not an update of the far one's track (which would refresh that track and
        leave the near post untracked, believed hundreds of metres away). With its foot in
        view (`_foot`), the foot's depression is compared the same way instead: a patch's
        width also grows when a second post joins it, its nearer foot does not."""
        if ob.left_clipped or ob.right_clipped or not self._post_shaped(ob):
            return True
        rng = track.range_at(ob.capture_time_s)
        if rng is None:
            return True
        foot = self._foot(ob)
        if foot is not None:
            # The foot is sharper than the width: within 4 sigma of the track's predicted
            # foot (its own std and the track's range std, through d delta / d rho) as well.
            # Else a far post's patch beside a near one cut by the border, which fits the
            # loose rule, takes the near post's track (two_obstacles sweep run 061).
            depression, depression_std, _ = foot
            near_m = max(rng - self.config.object_radius_m, 1e-6)
            predicted = math.atan2(ob.altitude_m, near_m)
            rng_std = track.range_std_at(ob.capture_time_s) or 0.0
            slope = ob.altitude_m / (near_m * near_m + ob.altitude_m**2)
            sharp = 4.0 * math.hypot(depression_std, slope * rng_std) + 2.0 * self._pixel_rad
            return abs(depression - predicted) <= min(
                0.5 * max(depression, predicted) + 3.0 * self._pixel_rad, sharp)
        return self._width_fits(track, ob) or self._merged_edge(track, ob) != 0

    def _width_fits(self, track: _Track, ob: FrameObstacle) -> bool:
        """The width rule of `_size_fits`, for a whole patch and a track with a range."""
        rng = track.range_at(ob.capture_time_s)
        if rng is None:
            return True
        predicted = 2.0 * math.asin(min(self.config.object_radius_m / max(rng, 1e-6), 1.0))
        size = ob.right_rad - ob.left_rad
        return abs(size - predicted) <= 0.5 * max(size, predicted) + 3.0 * self._pixel_rad

    def _wider_than_its_post(self, track: _Track, ob: FrameObstacle) -> bool:
        """A whole patch with no foot in view is wider than the track's post at capture,
        2 asin(R / rho), by more than 2 sigma: of its width (sqrt 2 pixels) and of the
        prediction from the track's range std. It holds the post and others beside it; an
        uncertain track's wide sigma leaves its patches to the width rule."""
        rng, rng_std = track.range_at(ob.capture_time_s), track.range_std_at(ob.capture_time_s)
        radius = self.config.object_radius_m
        if (rng is None or rng_std is None or not rng > radius or ob.left_clipped
                or ob.right_clipped or self._foot(ob) is not None):
            return False
        d_size_d_rho = 2.0 * radius / (rng * math.sqrt(rng * rng - radius * radius))
        std = math.sqrt(2.0 * self._pixel_rad**2 + (d_size_d_rho * rng_std) ** 2)
        return (ob.right_rad - ob.left_rad) - 2.0 * math.asin(radius / rng) > 2.0 * std

    def _merged_edge(self, track: _Track, ob: FrameObstacle) -> int:
        """-1 / +1: a patch wider than the track's post (`_wider_than_its_post`) whose left /
        right edge lies within 2 pixels of the post's predicted edge at capture: the post
        seen merged with others beside it, whose outer edge on that side is still the
        post's own (two_obstacles sweep run 010: three posts in one patch cut at the
        bottom, its width fused as one post's and gated until the track was lost, then read
        as a post at 45 m where the nearest stood at 103 m). 0 otherwise."""
        if not self._wider_than_its_post(track, ob):
            return 0
        rng, bearing = track.range_at(ob.capture_time_s), track.bearing_at(ob.capture_time_s)
        assert rng is not None and bearing is not None
        half = math.asin(self.config.object_radius_m / rng)
        tolerance = 2.0 * self._pixel_rad
        if abs(ob.left_rad - (bearing - half)) <= tolerance:
            return -1
        if abs(ob.right_rad - (bearing + half)) <= tolerance:
            return 1
        return 0

    def _foot(self, ob: FrameObstacle) -> tuple[float, float, float] | None:
        """(depression delta, its std, the centre's range) of a whole patch's foot
        (`TrackerConfig.foot_range`): its lowest point, delta below the horizontal from a
        camera H above home, lies H / tan(delta) away, the centre R beyond. None when the
        bottom or a side is cut by the border, the patch is not post-shaped, the camera is
        within 2 m of the ground, or the foot is within 3 pixels of the horizon (where a
        pixel is hundreds of metres of range)."""
        if (not self.config.foot_range or ob.bottom_clipped or ob.left_clipped
                or ob.right_clipped or not self._post_shaped(ob)):
            return None
        depression = -ob.bottom_elevation_rad
        if ob.altitude_m < 2.0 or not 3.0 * self._pixel_rad < depression < 0.5 * math.pi:
            return None
        std = math.hypot(self._pixel_rad, self.config.foot_attitude_std_rad)
        return (depression, std,
                ob.altitude_m / math.tan(depression) + self.config.object_radius_m)

    def _holds_more_than_one(self, ob: FrameObstacle, foot: tuple[float, float, float]
                             ) -> bool:
        """The patch is wider than one post at its foot's range by more than 2 sigma: of the
        width (sqrt 2 pixels of edge noise) and of the width predicted from the foot,
        2 asin(R / rho) with rho = H / tan(delta) + R, to first order in delta's std. A lone
        post taken for two loses only its width's range information (its foot's bearing is
        its middle), so the test leans that way."""
        depression, depression_std, rho = foot
        radius = self.config.object_radius_m
        if not rho > radius:
            return False
        d_size_d_rho = 2.0 * radius / (rho * math.sqrt(rho * rho - radius * radius))
        d_rho_d_depression = ob.altitude_m / math.sin(depression) ** 2
        predicted_std = d_size_d_rho * d_rho_d_depression * depression_std
        std = math.sqrt(2.0 * self._pixel_rad**2 + predicted_std**2)
        return (ob.right_rad - ob.left_rad) - 2.0 * math.asin(radius / rho) > 2.0 * std

    def _measurement(self, ob: FrameObstacle) -> BearingMeasurement | None:
        """The patch as a measurement: centre bearing and size when whole; the bearing of
        its visible edge when one side is cut by the border (passing a post close abeam, it
        stays cut for seconds: without it the track is lost while the post is in view, sweep
        run 022); None when both sides are cut or it is not post-shaped (`_post_shaped`)."""
        if ob.fills_width or not self._post_shaped(ob):
            return None
        if ob.left_clipped or ob.right_clipped:
            edge_sign = 1 if ob.left_clipped else -1
            return BearingMeasurement(
                capture_time_s=ob.capture_time_s,
                bearing_rad=ob.right_rad if ob.left_clipped else ob.left_rad,
                bearing_std_rad=self._pixel_rad, edge_sign=edge_sign)
        size = ob.right_rad - ob.left_rad
        if not 0.0 < size < math.pi:
            return None
        foot = self._foot(ob)
        if foot is None:
            return BearingMeasurement(
                capture_time_s=ob.capture_time_s, bearing_rad=ob.mid_rad,
                bearing_std_rad=self._pixel_rad, size_rad=size,
                size_std_rad=math.sqrt(2.0) * self._pixel_rad)
        depression, depression_std, rho = foot
        if not self._holds_more_than_one(ob, foot):
            return BearingMeasurement(
                capture_time_s=ob.capture_time_s, bearing_rad=ob.mid_rad,
                bearing_std_rad=self._pixel_rad, size_rad=size,
                size_std_rad=math.sqrt(2.0) * self._pixel_rad,
                base_depression_rad=depression, base_depression_std_rad=depression_std,
                camera_height_m=ob.altitude_m)
        # Two posts in one patch: the nearer one's foot is the patch's lowest point, and its
        # centre lies half its width (at the foot's range) inside the patch's edge on that
        # side. Feet level with each other (posts side by side) leave the middle.
        half = math.asin(min(self.config.object_radius_m / rho, 1.0))
        foot_bearing = ob.mid_rad if ob.foot_bearing_rad is None else ob.foot_bearing_rad
        if foot_bearing <= ob.mid_rad - self._pixel_rad:
            bearing = ob.left_rad + half
        elif foot_bearing >= ob.mid_rad + self._pixel_rad:
            bearing = ob.right_rad - half
        else:
            bearing = ob.mid_rad
        self._count("merged_patch")
        return BearingMeasurement(
            capture_time_s=ob.capture_time_s, bearing_rad=bearing,
            bearing_std_rad=2.0 * self._pixel_rad, base_depression_rad=depression,
            base_depression_std_rad=depression_std, camera_height_m=ob.altitude_m)

    def _new_filter(self) -> OosmEkf:
        model = RelativeModel(object_radius_m=self.config.object_radius_m)
        window = max(8, len(self._samples) + 4)
        filt = OosmEkf(RangeBearingEkf(model),
                       OosmConfig(window_samples=window, lost_after_s=self.config.lost_after_s,
                                  max_abs_bearing_rad=math.radians(89.0)))
        for sample in self._samples:
            filt.add_inertial(sample)
        return filt

    def _start(self, ob: FrameObstacle) -> _Track | None:
        if (self.config.foot_range and not ob.bottom_clipped
                and ob.bottom_elevation_rad >= 0.0):
            # Posts stand on the ground (`TrackerConfig.foot_range`): a patch whose bottom is
            # in view at or above the horizon is no whole post but a piece of one, the top
            # of a near post seen across a corner of a banked image; its width put a post at
            # 772 m where it stood at 95 m (two_obstacles sweep run 038).
            self._count("floating_patch_not_started")
            return None
        z = self._measurement(ob)
        if z is None or z.edge_sign != 0 or not self._samples:
            return None
        filt = self._new_filter()
        outcome = filt.add_measurement(z)
        self._count(outcome)
        if outcome is not Outcome.INITIALISED or filt.estimate() is None:
            return None
        track = _Track(self._next_id, filt, ob, ob.capture_time_s,
                       whole_seen_s=ob.capture_time_s)
        self._next_id += 1
        self._set_extent(track, ob)
        est = filt.estimate()
        assert est is not None
        track.record(est)
        self._tracks.append(track)
        self._count("track_started")
        return track

    def _update(self, track: _Track, ob: FrameObstacle) -> None:
        z = self._measurement(ob)
        if z is not None and z.size_rad is not None and self._wider_than_its_post(track, ob):
            # The post merged with others: its width is theirs too; only an outer edge
            # that is the post's own is fused (`_merged_edge`).
            sign = self._merged_edge(track, ob)
            if sign != 0:
                self._fuse_merged_edge(track, ob, sign)
            else:
                track.seen(ob)
                self._count("merged_not_fused")
                self._set_extent(track, ob)
            return
        track.seen(ob)
        if z is not None and z.edge_sign == 0:
            track.whole_seen_s = max(track.whole_seen_s, ob.capture_time_s)
        edge_after_s = self.config.edge_after_s
        if z is not None and (z.edge_sign == 0 or (
                edge_after_s is not None
                and ob.capture_time_s - track.whole_seen_s >= edge_after_s)):
            outcome = track.filter.add_measurement(z)
            self._count(outcome if z.edge_sign == 0 else f"edge_{outcome.value}")
            if z.base_depression_rad is not None:
                track.feet_gated = track.feet_gated + 1 if outcome is Outcome.GATED else 0
                if track.feet_gated >= 2:
                    self._restart_on_foot(track, z)
        else:
            self._count("clipped_not_fused")
        self._set_extent(track, ob)

    def _fuse_merged_edge(self, track: _Track, ob: FrameObstacle, sign: int) -> None:
        """Fuse the left (-1) or right (+1) edge of a merged patch as the track's post's."""
        track.seen(ob)
        outcome = track.filter.add_measurement(BearingMeasurement(
            capture_time_s=ob.capture_time_s,
            bearing_rad=ob.left_rad if sign < 0 else ob.right_rad,
            bearing_std_rad=self._pixel_rad, edge_sign=sign))
        self._count(f"merged_edge_{outcome.value}")
        self._set_extent(track, ob)

    def _restart_on_foot(self, track: _Track, z: BearingMeasurement) -> None:
        """Start the track's filter again from `z`, its second foot in a row the filter gated.

        A foot ranges a post within metres wherever it is seen (`TrackerConfig.foot_range`);
        a filter that refuses two in a row holds a range it took from a width, before any
        foot was in view, and widths lie when posts merge in one patch (two_obstacles sweep
        run 036: a post 99 m away, merged with one behind it, started at 77 m; its feet,
        87-91 m, were gated while it closed). A consistent filter gates two in a row about
        once in 1e5 patches, and then restarts on a good foot. The restarted track takes a
        new id: the old estimate may have been another post's (two posts in one patch), and
        whoever follows a track by its id (the laws, the consistency figures) must not join
        two posts' histories (two_obstacles run 077)."""
        filt = self._new_filter()
        outcome = filt.add_measurement(z)
        track.feet_gated = 0
        est = filt.estimate()
        if outcome is Outcome.INITIALISED and est is not None:
            track.filter = filt
            track.track_id = self._next_id
            self._next_id += 1
            track.bearing_history.clear()
            track.record(est)
            self._count("restarted_on_foot")

    def _set_extent(self, track: _Track, ob: FrameObstacle) -> None:
        est = track.filter.estimate()
        if est is None:
            return
        rho = max(est.range_m - self.config.object_radius_m, 1.0)
        if not ob.top_clipped:
            track.top_altitude_m = ob.altitude_m + rho * math.tan(ob.top_elevation_rad)
        else:
            track.top_altitude_m = math.inf
        if not ob.bottom_clipped:
            track.bottom_altitude_m = ob.altitude_m + rho * math.tan(ob.bottom_elevation_rad)
        else:
            track.bottom_altitude_m = -math.inf

    def tracks(self) -> list[TrackedObstacle]:
        """Every live track at the filters' current time, nearest first."""
        out: list[TrackedObstacle] = []
        for track in self._tracks:
            est = track.filter.estimate()
            if est is None:
                continue
            out.append(TrackedObstacle(
                track_id=track.track_id, time_s=est.time_s,
                range_m=max(est.range_m, self.config.object_radius_m + 0.5),
                bearing_rad=float(wrap_pi(est.bearing_rad)),
                radius_m=self.config.object_radius_m, range_std_m=est.range_std_m,
                last_seen_s=track.last_seen_s, last=track.last,
                top_altitude_m=track.top_altitude_m, bottom_altitude_m=track.bottom_altitude_m,
                bearing_std_rad=est.bearing_std_rad))
        out.sort(key=lambda t: t.range_m)
        return out

    def track_covariances(self) -> dict[int, FloatArray]:
        """track id -> its filter's (range, bearing) covariance now, for every live track with
        an estimate (`tracks()` hands out the range sigma only): a snapshot for displays, of
        read-only copies, so that nothing done to it reaches the filters."""
        out: dict[int, FloatArray] = {}
        for track in self._tracks:
            est = track.filter.estimate()
            if est is not None:
                cov = np.array(est.covariance, dtype=float)
                cov.setflags(write=False)
                out[track.track_id] = cov
        return out


def ray_circle_depth_m(bearing_rad: FloatArray, centre_range_m: float, centre_bearing_rad: float,
                       radius_m: float) -> FloatArray:
    """Distance along each horizontal ray to a circle (inf where the ray misses it)."""
    rel = np.asarray(bearing_rad, dtype=np.float64) - centre_bearing_rad
    along = centre_range_m * np.cos(rel)
    cross2 = (centre_range_m * np.sin(rel)) ** 2
    inside = radius_m**2 - cross2
    hit = (inside >= 0.0) & (along > 0.0)
    depth = np.full(rel.shape, np.inf)
    depth[hit] = np.maximum(along[hit] - np.sqrt(inside[hit]), 0.0)
    return depth


@dataclass(frozen=True)
class OverheadSolution:
    """A wide obstacle across the path (a deck): where it is along the course, its heights.

    along_m: the position of its near face along the course axis; bottom_m / top_m: its
    bottom and top altitude above home (top inf when the top was clipped); baseline_m: the
    distance flown over the observations used.
    """

    along_m: float
    bottom_m: float
    top_m: float
    baseline_m: float
    observations: int


class ParallaxRanger:
    """Range of an obstacle too wide for its angular size to mean anything (an overpass deck
    spanning the image), from the motion parallax of its bottom edge.

    The edge is a horizontal line at unknown along-course position X and altitude H; an
    observation at along-course s_k, altitude h_k sees it at elevation e_k, so
    tan(e_k) (X - s_k) = H - h_k, i.e. tan(e_k) X - H = tan(e_k) s_k - h_k: linear least
    squares in (X, H) over the window. The same with the top edge gives its altitude once X
    is known. Needs `min_baseline_m` of flight and elevations that change.
    """

    def __init__(self, window_s: float = 6.0, min_baseline_m: float = 15.0,
                 min_observations: int = 6) -> None:
        if not (window_s > 0.0 and min_baseline_m > 0.0 and min_observations >= 2):
            raise ValueError("ParallaxRanger needs window_s > 0, min_baseline_m > 0 and "
                             "min_observations >= 2")
        self.window_s = window_s
        self.min_baseline_m = min_baseline_m
        self.min_observations = min_observations
        self._obs: deque[tuple[float, float, float, float, float | None]] = deque()

    def add(self, time_s: float, along_m: float, altitude_m: float, bottom_elevation_rad: float,
            top_elevation_rad: float | None) -> None:
        """One observation of the edge(s); non-finite values are refused."""
        values = (time_s, along_m, altitude_m, bottom_elevation_rad)
        if not all(math.isfinite(v) for v in values) or (
                top_elevation_rad is not None and not math.isfinite(top_elevation_rad)):
            raise ValueError("ParallaxRanger.add needs finite values")
        self._obs.append((time_s, along_m, altitude_m, bottom_elevation_rad, top_elevation_rad))
        while self._obs and self._obs[0][0] < time_s - self.window_s:
            self._obs.popleft()

    def clear(self) -> None:
        self._obs.clear()

    def bottom_elevation_span_rad(self) -> float:
        """How far the bottom edge has moved in the image over the window (max - min of its
        elevation; 0 with no observation): the parallax a solution rests on."""
        if not self._obs:
            return 0.0
        values = [o[3] for o in self._obs]
        return max(values) - min(values)

    @property
    def last_time_s(self) -> float | None:
        return self._obs[-1][0] if self._obs else None

    def solve(self) -> OverheadSolution | None:
        """The least-squares (X, H) (None: too few observations, too short a baseline, an
        ill-conditioned or behind-the-aircraft solution)."""
        if len(self._obs) < self.min_observations:
            return None
        obs = np.asarray([o[:4] for o in self._obs], dtype=np.float64)
        s, h, tan_e = obs[:, 1], obs[:, 2], np.tan(obs[:, 3])
        baseline = float(np.max(s) - np.min(s))
        if baseline < self.min_baseline_m:
            return None
        a = np.column_stack([tan_e, -np.ones_like(tan_e)])
        b = tan_e * s - h
        if np.linalg.cond(a) > 1e6:
            return None
        (x, bottom), *_ = np.linalg.lstsq(a, b, rcond=None)
        if not (math.isfinite(x) and math.isfinite(bottom)) or x <= float(s[-1]):
            return None
        tops = [o[2] + (x - o[1]) * math.tan(o[4]) for o in self._obs if o[4] is not None]
        top = float(np.median(tops)) if tops else math.inf
        return OverheadSolution(float(x), float(bottom), top, baseline, len(self._obs))
