"""The behaviour plug-in interface: what a behaviour sees at a tick (`BehaviourInputs`), the
observations the pipeline hands its optional hooks, the `Behaviour` protocol itself and the
optional hooks as runtime-checkable Protocols (see gcs.behaviours' module docstring).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from gcs.config_schema import GcsConfig
from gcs.link import AttitudeLimits, MissionItemInt
from gcs.mqtt_commands import TrackTarget
from gcs.vehicle_state import Telemetry
from guidance.messages import AttitudeSetpoint
from guidance.obstacle_map import PriorMap
from vision.camera import CameraSpec
from vision.frames import euler_from_quaternion, rotation_ned_from_body
from vision.messages import Blob, RangeBearingEstimate


@dataclass(frozen=True)
class BehaviourInputs:
    """What a behaviour sees at one control tick.

    time_s: the vehicle's clock (time_boot_ms / 1000) of the tick; telemetry: the latest
    samples; estimate: the OOSM-EKF's range and bearing at its own time (None without a
    track); limits: ROLL_LIMIT_DEG / PTCH_LIM_* as read at connect.
    """

    time_s: float
    telemetry: Telemetry
    estimate: RangeBearingEstimate | None
    limits: AttitudeLimits


@dataclass(frozen=True)
class FrameObservation:
    """One camera frame the pipeline segmented, for a behaviour with an ``observe_frame``
    method (optional: the pipeline calls it when present, for every processed frame).

    capture_time_s: vehicle clock of the capture; camera: the optics the pipeline processed
    it with; roll/pitch/yaw_rad: body attitude at capture; lat_rad, lon_rad, relative_alt_m:
    position at capture (CAMERA_IMAGE_CAPTURED); blob: the largest red patch, None when the
    frame shows none.
    """

    capture_time_s: float
    camera: CameraSpec
    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    lat_rad: float
    lon_rad: float
    relative_alt_m: float
    blob: Blob | None


@dataclass(frozen=True)
class DistanceObservation:
    """One DISTANCE_SENSOR reading, for a behaviour with an ``observe_distance`` method
    (optional: the pipeline calls it when present, for every reading of the target system).

    time_s: vehicle clock of the reading (time_boot_ms / 1000); range_m: the measured
    distance, None when the sensor reports no return (current >= max_distance, or
    signal_quality 1, MAVLink's "invalid signal"); min_range_m / max_range_m: the sensor's
    limits; orientation: MAV_SENSOR_ORIENTATION (0 = forward, body x; 100 = CUSTOM, the
    direction given by `quaternion`); telemetry: the latest telemetry when the reading
    arrived (its pose is older than `time_s` by up to a telemetry period); quaternion: the
    MAVLink 2 extension field as sent (the sensor's orientation in the body frame, w, x, y,
    z), None when the message has none. `beam_body` is the beam's direction in the body
    frame the two fields give.

    Mission uploads: a behaviour with a ``take_mission`` method (returning a list of
    `gcs.link.MissionItemInt`, item 0 = home, or None) has it polled by the daemon, which
    uploads what it returns with the mission protocol and reports the outcome to
    ``mission_result(error: str | None)``; before the first poll the daemon downloads the
    vehicle's mission and hands it to ``mission_downloaded(items)``.
    """

    time_s: float
    range_m: float | None
    min_range_m: float
    max_range_m: float
    orientation: int
    telemetry: Telemetry
    quaternion: tuple[float, float, float, float] | None = None

    @property
    def beam_body(self) -> tuple[float, float, float] | None:
        """The beam in the body frame (`sensor_beam_body`), None when not known."""
        return sensor_beam_body(self.orientation, self.quaternion)


# A CUSTOM orientation's quaternion is refused when its norm is farther than this from 1
# (float32 on the wire keeps a unit quaternion's norm within 1e-7 of 1; 0 is "invalid").
_QUATERNION_NORM_TOLERANCE = 0.01


def sensor_beam_body(orientation: int, quaternion: Sequence[float] | None
                     ) -> tuple[float, float, float] | None:
    """The DISTANCE_SENSOR beam's unit direction in the body frame: body x for
    MAV_SENSOR_ROTATION_NONE; for MAV_SENSOR_ROTATION_CUSTOM the sensor x axis (common.xml:
    "zero-rotation is along the vehicle body x-axis") turned by the message's quaternion q,
    i.e. the first column of R(q). None for any other orientation, and for CUSTOM with a
    quaternion that is missing, not finite, or not of unit norm (0 means "invalid")."""
    if orientation == mavlink2.MAV_SENSOR_ROTATION_NONE:
        return (1.0, 0.0, 0.0)
    if orientation != mavlink2.MAV_SENSOR_ROTATION_CUSTOM or quaternion is None:
        return None
    q = np.asarray(quaternion, dtype=np.float64).reshape(-1)
    if q.shape != (4,) or not np.all(np.isfinite(q)):
        return None
    norm = float(np.linalg.norm(q))
    if abs(norm - 1.0) > _QUATERNION_NORM_TOLERANCE:
        return None
    x = rotation_ned_from_body(*euler_from_quaternion(q / norm))[:, 0]
    return (float(x[0]), float(x[1]), float(x[2]))


def distance_observation(msg: Any, telemetry: Telemetry) -> DistanceObservation:
    """The `DistanceObservation` of a DISTANCE_SENSOR message (pymavlink), with the latest
    telemetry: cm to m, no return at current >= max_distance or signal_quality 1, and the
    quaternion when the message carries the MAVLink 2 extension (None for MAVLink 1)."""
    max_m = msg.max_distance / 100.0
    current_m = msg.current_distance / 100.0
    no_return = current_m >= max_m or msg.signal_quality == 1
    raw = getattr(msg, "quaternion", None)
    quaternion = None if raw is None or len(raw) != 4 else (
        float(raw[0]), float(raw[1]), float(raw[2]), float(raw[3]))
    return DistanceObservation(msg.time_boot_ms / 1000.0, None if no_return else current_m,
                               msg.min_distance / 100.0, max_m, int(msg.orientation),
                               telemetry, quaternion)


class Behaviour(Protocol):
    """The plug-in interface (see the module docstring)."""

    name: str

    def wants_command(self, state: BehaviourInputs) -> bool: ...

    def step(self, inputs: BehaviourInputs) -> AttitudeSetpoint | None: ...

    def hand_back(self, inputs: BehaviourInputs, reason: str) -> None: ...

    def report(self) -> dict[str, object]: ...


@runtime_checkable
class FrameObserver(Protocol):
    """A behaviour that sees every processed camera frame's detection, after the pipeline's
    own vision (`FrameObservation`)."""

    def observe_frame(self, observation: FrameObservation) -> None: ...


@runtime_checkable
class RawFrameObserver(Protocol):
    """A behaviour that runs its own vision: every received frame that passed the age checks,
    before the pipeline's, with the optics it was taken with; True when it used the frame."""

    def observe_raw_frame(self, frame: Any, spec: CameraSpec | None = None) -> bool: ...


@runtime_checkable
class DistanceObserver(Protocol):
    """A behaviour that reads the target system's DISTANCE_SENSOR (`DistanceObservation`)."""

    def observe_distance(self, obs: DistanceObservation) -> None: ...


@runtime_checkable
class MissionReader(Protocol):
    """A behaviour that reads the vehicle's mission (the vision avoidance looks along its
    legs): the daemon downloads it into `mission_downloaded` and uploads nothing."""

    def mission_downloaded(self, items: list[MissionItemInt]) -> None: ...


@runtime_checkable
class MissionPlanner(Protocol):
    """A behaviour that flies by mission uploads: the daemon downloads the vehicle's mission
    into `mission_downloaded`, polls `take_mission` (item 0 = home; None: nothing new),
    uploads what it returns and reports the outcome to `mission_result` (None = accepted)."""

    def mission_downloaded(self, items: list[MissionItemInt]) -> None: ...

    def take_mission(self) -> list[MissionItemInt] | None: ...

    def mission_result(self, error: str | None) -> None: ...


@runtime_checkable
class TargetTaker(Protocol):
    """A behaviour that takes the operator's ``track_target`` command (gcs.mqtt_daemon hands
    its `TrackTarget` arguments); the reply's fields, ValueError to refuse."""

    def track_target(self, args: TrackTarget) -> dict[str, object]: ...


@runtime_checkable
class ProgressReporter(Protocol):
    """A behaviour with a progress signal of its own for the daemon's safety floor
    (gcs.safety_floor): a number that grows as the behaviour gets on (the time its target was
    last seen, waypoints passed); while it grows the behaviour is making progress."""

    def progress(self) -> float: ...


@runtime_checkable
class FloorAware(Protocol):
    """A behaviour that trades altitude (the dive under an overpass) and so plans inside the
    daemon's altitude floor (gcs.safety_floor: `min_altitude_m`, `lookahead_s`), which would
    otherwise take command from it mid-manoeuvre."""

    def safety_floor(self, min_altitude_m: float, lookahead_s: float) -> None: ...


@runtime_checkable
class PriorMapUser(Protocol):
    """A behaviour that plans through, or checks its guarantee against, an a priori map."""

    def use_prior_map(self, prior: PriorMap) -> None: ...


@runtime_checkable
class ReportWriter(Protocol):
    """A behaviour that writes its own files (plots) into a flight's report folder."""

    def write_report_files(self, report_dir: Path) -> object: ...


@runtime_checkable
class OneShot(Protocol):
    """A behaviour that ends on its own (the step script): `finished` once it has, and how
    (`ended_by`, None while it runs). The pipeline hands back on the tick it finishes; an
    operator's start builds a new run of a finished one instead of resuming it."""

    @property
    def finished(self) -> bool: ...

    @property
    def ended_by(self) -> str | None: ...


@dataclass(frozen=True)
class BehaviourHooks:
    """The optional faces of one behaviour that the pipeline calls per frame or per tick,
    found once when the behaviour is set: an isinstance check against a runtime-checkable
    Protocol walks the Protocol's members on every call, which cost ~4 % of a sweep flight
    when done per frame and per tick."""

    raw_frames: RawFrameObserver | None
    frames: FrameObserver | None
    distances: DistanceObserver | None
    progress: ProgressReporter | None
    one_shot: OneShot | None

    @classmethod
    def of(cls, behaviour: Behaviour) -> BehaviourHooks:
        return cls(
            raw_frames=behaviour if isinstance(behaviour, RawFrameObserver) else None,
            frames=behaviour if isinstance(behaviour, FrameObserver) else None,
            distances=behaviour if isinstance(behaviour, DistanceObserver) else None,
            progress=behaviour if isinstance(behaviour, ProgressReporter) else None,
            one_shot=behaviour if isinstance(behaviour, OneShot) else None,
        )


class IdleBehaviour:
    """"none": never takes command; the daemon only watches (telemetry, video, estimates)."""

    name = "none"

    def __init__(self, config: GcsConfig) -> None:
        if config.gains or config.steps:
            raise ValueError("behaviour 'none' takes no gains and no steps")

    def wants_command(self, state: BehaviourInputs) -> bool:
        return False

    def step(self, inputs: BehaviourInputs) -> AttitudeSetpoint | None:
        return None

    def hand_back(self, inputs: BehaviourInputs, reason: str) -> None:
        return None

    def report(self) -> dict[str, object]:
        return {}
