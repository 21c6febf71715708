"""The ground station's processing chain as plain components over typed messages (seed Fig
4.7, A.4.4: vision, the delayed-measurement EKF and guidance run on the ground station, roll
and pitch commands go to the autopilot):

    MAVLink messages --> TelemetryBuilder (ATTITUDE, VFR_HUD, HEARTBEAT, WIND, ...)
                    \\-> VideoReceiver --> ReceivedFrame --> VisionStage (segmentation +
                         geometry) --> BearingMeasurement --> EstimatorStage (OOSM-EKF, fed
                         with the frame's capture time on the vehicle clock)
    every ATTITUDE and every fused measurement --> control tick --> Behaviour --> clamp -->
                         SET_ATTITUDE_TARGET; ModeManager --> DO_SET_MODE GUIDED / AUTO

`Pipeline.on_message` consumes one decoded message and returns the messages to send. It has
no sockets, no clock of its own and no randomness: every decision is a function of the
messages in the order they arrived, timed by the vehicle's clock (time_boot_ms of the
autopilot's messages; the frame receiver runs on that clock too). That is what lets `gcs
replay` feed a tlog through a new Pipeline and get the setpoints of the flight byte for byte.
The local clock enters only as `local_s`, for the latency figures. A vehicle that reboots
starts its clock again: once the link has confirmed the step back, the pipeline times
everything on the new clock (`_restart_clock`).

Stale frames: a frame captured more than `max_frame_age_s` (vehicle clock) before the newest
telemetry is dropped and counted instead of being processed late; one stamped more than that
ahead of the telemetry (a camera on another clock) is dropped as `frames_future`.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from gcs.behaviours import (
    Behaviour,
    BehaviourHooks,
    BehaviourInputs,
    FloorAware,
    FrameObservation,
)
from gcs.behaviours.interface import distance_observation
from gcs.latency import LatencyTracker
from gcs.link import LIMIT_PARAMETERS, AttitudeLimits
from gcs.link_types import REBOOT_STEP_BACK_MS
from gcs.safety_floor import SafetyConfig, SafetyMonitor
from gcs.setpoints import (
    GUIDED,
    CommandState,
    ModeManager,
    SetpointSchedule,
    attitude_target,
    clamp_setpoint,
)
from gcs.timesync import ClockMap
from gcs.vehicle_state import AUTOPILOT_COMPONENT_ID, Telemetry, TelemetryBuilder
from gcs.video_receiver import ReceivedFrame, ReceiverLimits, VideoReceiver
from vision.calibration import CameraCalibration, load_calibration, undistort_pixels
from vision.camera import CameraSpec
from vision.frames import euler_from_quaternion
from vision.geometry import half_pixel_angle_rad, obstacle_edge_bearings
from vision.messages import BearingMeasurement, Blob, InertialSample, RangeBearingEstimate
from vision.oosm import OosmConfig, OosmEkf, Outcome
from vision.range_bearing_ekf import RangeBearingEkf, RelativeModel
from vision.segmentation import SegmentationConfig, SegmentationMode, segment

VIDEO_MESSAGES = frozenset({"CAMERA_IMAGE_CAPTURED", "DATA_TRANSMISSION_HANDSHAKE",
                            "ENCAPSULATED_DATA"})


@dataclass(frozen=True)
class VisionConfig:
    """[vision]: the camera the ground station processes and how it measures the object.

    camera_id: CAMERA_IMAGE_CAPTURED camera_id to use (0 = any); the mount and optics must
    match the aircraft's camera. object_radius_m: known radius of the tracked object (adds
    the angular-size measurement, hence range); bearing_std_rad: bearing noise, 1 sigma.
    """

    camera_id: int = 1
    width_px: int = 640
    height_px: int = 480
    hfov_deg: float = 60.0
    azimuth_deg: float = 0.0
    depression_deg: float = 0.0
    min_area_px: int = 20
    bearing_std_rad: float = 0.01
    object_radius_m: float | None = None
    calibration_file: str | None = None

    def __post_init__(self) -> None:
        if not 0 <= self.camera_id <= 255:
            raise ValueError(f"vision.camera_id must be 0..255, got {self.camera_id}")
        if self.min_area_px < 1:
            raise ValueError(f"vision.min_area_px must be >= 1, got {self.min_area_px}")
        if not (math.isfinite(self.bearing_std_rad) and self.bearing_std_rad > 0.0):
            raise ValueError(f"vision.bearing_std_rad must be > 0, got {self.bearing_std_rad}")
        self.spec()  # CameraSpec validates the optics
        self.calibration()  # a calibration that cannot be read fails here, naming the file

    def calibration(self) -> CameraCalibration | None:
        """The lens calibration of `calibration_file` (vision.calibration), None without."""
        if self.calibration_file is None:
            return None
        return load_calibration(self.calibration_file, self.width_px, self.height_px)

    def spec(self) -> CameraSpec:
        return CameraSpec(self.width_px, self.height_px, math.radians(self.hfov_deg),
                          math.radians(self.azimuth_deg), math.radians(self.depression_deg))


@dataclass(frozen=True)
class PipelineConfig:
    """Everything the Pipeline needs besides its behaviour."""

    target_system: int = 1
    setpoint_rate_hz: float = 25.0
    max_setpoint_rate_hz: float = 50.0
    max_frame_age_s: float = 1.0
    mode_retry_s: float = 2.0
    vision: VisionConfig = field(default_factory=VisionConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)

    def __post_init__(self) -> None:
        if not 1 <= self.target_system <= 255:
            raise ValueError(f"target_system must be 1..255, got {self.target_system}")
        if not (math.isfinite(self.max_frame_age_s) and self.max_frame_age_s > 0.0):
            raise ValueError(f"max_frame_age_s must be > 0, got {self.max_frame_age_s}")
        SetpointSchedule(self.setpoint_rate_hz, self.max_setpoint_rate_hz)


def row_extremes(pixels_uv: np.ndarray) -> np.ndarray:
    """The leftmost and rightmost pixel of each row of a patch, (M, 2) as (u, v).

    Along one image row the horizontal bearing of a pixel ray is monotonic in u (the rays of a
    row span a plane through the camera centre; the bearing turns one way along it unless the
    plane contains the vertical, i.e. unless the camera looks straight up or down), so the
    patch's extreme bearings are at these pixels: the same result as all the pixels, from a
    few hundred instead of tens of thousands.
    """
    uv = np.asarray(pixels_uv, dtype=np.float64)
    if len(uv) < 3:
        return uv
    # Contiguous column copies: numpy's diffs over the strided (N, 2) columns cost twice as
    # much, and this runs on every pixel of every frame.
    u, v = uv[:, 0].copy(), uv[:, 1].copy()
    dv = v[1:] - v[:-1]
    if (dv < 0).any() or ((u[1:] < u[:-1]) & (dv == 0)).any():
        uv = uv[np.lexsort((uv[:, 0], uv[:, 1]))]
        v = uv[:, 1].copy()
        dv = v[1:] - v[:-1]
    change = dv != 0
    keep = np.empty(len(uv), dtype=bool)  # first or last pixel of its row
    keep[0] = keep[-1] = True
    keep[1:-1] = change[:-1] | change[1:]
    return uv[np.flatnonzero(keep)]


class VisionStage:
    """ReceivedFrame -> BearingMeasurement of the largest patch of red (seed 3.6, 4.6).

    The bearing is the midpoint of the patch's exact edge bearings (roll and pitch removed,
    `vision.geometry.obstacle_edge_bearings`, seed eq 3.28-3.29 with its erratum); the angular
    size is the edge-to-edge width plus one pixel (an edge pixel's centre lies half a pixel
    inside the silhouette on each side).
    """

    def __init__(self, config: VisionConfig) -> None:
        self.config = config
        self.spec = config.spec()
        self._segmentation = SegmentationConfig(mode=SegmentationMode.TARGET,
                                                min_area_px=config.min_area_px)
        self._pixel_rad = 2.0 * half_pixel_angle_rad(self.spec)
        self.last_blob: Blob | None = None
        self.calibration = config.calibration()

    def accepts(self, frame: ReceivedFrame) -> bool:
        return self.config.camera_id in (0, frame.camera_id)

    def process(self, frame: ReceivedFrame) -> BearingMeasurement | None:
        """The measurement of `frame` (None: nothing detected); ValueError for a frame that
        does not match the configured camera."""
        h, w = frame.image.shape[:2]
        if (w, h) != (self.spec.width_px, self.spec.height_px):
            raise ValueError(f"frame {frame.image_index} of camera {frame.camera_id} is {w}x{h}, "
                             f"vision expects {self.spec.width_px}x{self.spec.height_px}")
        roll, pitch, _ = euler_from_quaternion(frame.attitude_q)
        blobs = segment(frame.image, self._segmentation)
        self.last_blob = blobs[0] if blobs else None
        if not blobs:
            return None
        edges = row_extremes(blobs[0].pixels_uv)
        if self.calibration is not None:
            # A real lens: the silhouette's edge pixels moved onto the spec's pinhole first.
            edges = undistort_pixels(self.calibration, edges, self.spec)
        left, right = obstacle_edge_bearings(self.spec, edges, roll, pitch)
        size = right - left + self._pixel_rad
        radius = self.config.object_radius_m
        return BearingMeasurement(
            capture_time_s=frame.capture_time_boot_ms / 1000.0,
            bearing_rad=0.5 * (left + right), bearing_std_rad=self.config.bearing_std_rad,
            size_rad=size if radius is not None and 0.0 < size < math.pi else None)


class EstimatorStage:
    """The OOSM-EKF (seed 3.4.1, Alg. 4) fed with ATTITUDE + airspeed as its inertial input
    and with each measurement at its capture time, both on the vehicle clock."""

    def __init__(self, config: VisionConfig, oosm: OosmConfig | None = None) -> None:
        model = RelativeModel(camera_azimuth_rad=math.radians(config.azimuth_deg),
                              object_radius_m=config.object_radius_m)
        self.filter = OosmEkf(RangeBearingEkf(model), oosm)
        self.outcomes: Counter[str] = Counter()

    def add_telemetry(self, telemetry: Telemetry) -> Outcome | None:
        """Predict to the newest ATTITUDE (None when airspeed is still unknown)."""
        att, air = telemetry.attitude, telemetry.air_data
        if att is None or air is None or not air.airspeed_mps > 0.0:
            return None
        if abs(att.roll_rad) >= math.pi / 2:
            return None
        wind_n, wind_e = (0.0, 0.0) if telemetry.wind is None else \
            telemetry.wind.velocity_to_ned_mps
        sample = InertialSample(att.time_boot_ms / 1000.0, air.airspeed_mps, att.roll_rad,
                                heading_rad=att.yaw_rad, pitch_rad=att.pitch_rad,
                                wind_north_mps=wind_n, wind_east_mps=wind_e)
        outcome = self.filter.add_inertial(sample)
        self.outcomes[outcome.value] += 1
        return outcome

    def add_measurement(self, z: BearingMeasurement) -> Outcome:
        outcome = self.filter.add_measurement(z)
        self.outcomes[outcome.value] += 1
        return outcome

    def estimate(self) -> RangeBearingEstimate | None:
        return self.filter.estimate()


@dataclass
class PipelineStats:
    """What the pipeline did, counted."""

    messages: int = 0
    other_systems: int = 0
    telemetry_rejected: int = 0
    frames_received: int = 0
    frames_stale: int = 0
    frames_future: int = 0
    frames_other_camera: int = 0
    frames_bad: int = 0
    frames_processed: int = 0
    frames_without_detection: int = 0
    measurements_fused: int = 0
    setpoints_sent: int = 0
    mode_commands_sent: int = 0
    clock_restarts: int = 0
    last_error: str = ""


_FUSED = (Outcome.FUSED, Outcome.INITIALISED)


class Pipeline:
    """Messages in, messages out, on the vehicle clock (module docstring)."""

    def __init__(self, config: PipelineConfig, behaviour: Behaviour,
                 receiver_limits: ReceiverLimits | None = None) -> None:
        self.config = config
        self._behaviour = behaviour
        self._hooks = BehaviourHooks.of(behaviour)
        self.stats = PipelineStats()
        self.latency = LatencyTracker()
        self.telemetry = TelemetryBuilder(config.target_system)
        self.receiver = VideoReceiver(receiver_limits)
        self.vision = VisionStage(config.vision)
        self.estimator = EstimatorStage(config.vision)
        self.modes = ModeManager(config.target_system, retry_s=config.mode_retry_s)
        self.safety = SafetyMonitor(config.safety)
        if isinstance(behaviour, FloorAware):
            behaviour.safety_floor(config.safety.min_altitude_m, config.safety.lookahead_s)
        self.schedule = SetpointSchedule(config.setpoint_rate_hz, config.max_setpoint_rate_hz)
        self.limits: AttitudeLimits | None = None
        self.clock_map: ClockMap | None = None
        self.vehicle_time_s: float | None = None
        self._params: dict[str, float] = {}
        self._setpoint_times: list[list[float]] = []
        self._stopping = False
        self.operator_hold = False
        """Set by an operator's stop_behaviour (gcs.mqtt_daemon): the behaviour may not take
        command, and lets go of it if it holds it, until cleared."""
        self.last_frames: dict[int, ReceivedFrame] = {}
        """The newest frame of each camera id (the web view draws it; gcs.web)."""

    @property
    def behaviour(self) -> Behaviour:
        return self._behaviour

    @behaviour.setter
    def behaviour(self, behaviour: Behaviour) -> None:
        self._behaviour = behaviour
        self._hooks = BehaviourHooks.of(behaviour)

    # -- input ---------------------------------------------------------------------------

    def on_message(self, msg: Any, local_s: float = 0.0) -> list[Any]:
        """Consume one message of any system; the messages to send in answer."""
        self.stats.messages += 1
        if msg.get_srcSystem() != self.config.target_system:
            self.stats.other_systems += 1
            return []
        kind = msg.get_type()
        if kind in VIDEO_MESSAGES:
            out: list[Any] = []
            clock = self.vehicle_time_s or 0.0
            for frame in self.receiver.feed(msg, clock):
                out.extend(self._on_frame(frame, local_s))
            return out
        if kind == "PARAM_VALUE":
            self._on_param(msg)
            return []
        if kind == "DISTANCE_SENSOR":
            self._on_distance(msg)
            return []
        try:
            changed = self.telemetry.update(msg)
        except ValueError as exc:
            self.stats.telemetry_rejected += 1
            self.stats.last_error = str(exc)
            return []
        if not changed:
            return []
        if msg.get_srcComponent() == AUTOPILOT_COMPONENT_ID:
            t_ms = getattr(msg, "time_boot_ms", None)
            if isinstance(t_ms, int):
                t_s = t_ms / 1000.0
                if (self.vehicle_time_s is not None
                        and t_s < self.vehicle_time_s - REBOOT_STEP_BACK_MS / 1000.0):
                    self._restart_clock(t_s)
                self.vehicle_time_s = max(self.vehicle_time_s or 0.0, t_s)
        if kind == "ATTITUDE":
            self.estimator.add_telemetry(self.telemetry.snapshot())
            return self._tick(fresh=False)
        # A HEARTBEAT's mode is acted on at the next ATTITUDE tick, not at the HEARTBEAT: it
        # carries no time, and the first one of a vehicle back after silence (rebooted, its
        # new clock not yet confirmed by the link) would be timed on the old clock.
        return []

    def _restart_clock(self, time_s: float) -> None:
        """The vehicle rebooted (its clock went back, and the link, which holds a step back
        until the vehicle confirms it, passed it: gcs.vehicle_link): from here everything is
        timed on the new clock -- mode events, the setpoint schedule, the safety floor, the
        estimator (its history is of the old clock) and the setpoint-rate stretches."""
        self.stats.clock_restarts += 1
        self.vehicle_time_s = time_s
        self.modes.restart_clock(time_s)
        self.safety.restart_clock(time_s)
        self.schedule.reset()
        self.estimator = EstimatorStage(self.config.vision)
        if self.streaming:
            self._setpoint_times.append([])

    def _on_param(self, msg: Any) -> None:
        raw = msg.param_id
        name = (raw.decode("ascii", "replace") if isinstance(raw, bytes) else str(raw))
        name = name.rstrip("\x00")
        if name in LIMIT_PARAMETERS and math.isfinite(msg.param_value):
            self._params[name] = float(msg.param_value)
            if all(p in self._params for p in LIMIT_PARAMETERS):
                try:
                    self.limits = AttitudeLimits(
                        math.radians(self._params["ROLL_LIMIT_DEG"]),
                        math.radians(self._params["PTCH_LIM_MAX_DEG"]),
                        math.radians(self._params["PTCH_LIM_MIN_DEG"]))
                except ValueError as exc:
                    self.stats.last_error = f"attitude limits refused: {exc}"

    def _on_distance(self, msg: Any) -> None:
        """Hand a DISTANCE_SENSOR reading to a `DistanceObserver` behaviour."""
        behaviour = self._hooks.distances
        if behaviour is None:
            return
        behaviour.observe_distance(distance_observation(msg, self.telemetry.snapshot()))

    def on_frame(self, frame: ReceivedFrame, local_s: float) -> list[Any]:
        """Consume a frame that came another way than MAVLink (a video stream,
        gcs.stream_camera); the messages to send in answer."""
        return self._on_frame(frame, local_s)

    def _on_frame(self, frame: ReceivedFrame, local_s: float) -> list[Any]:
        self.stats.frames_received += 1
        self.last_frames[frame.camera_id] = frame
        if not self.vision.accepts(frame):
            self.stats.frames_other_camera += 1
            return []
        capture_s = frame.capture_time_boot_ms / 1000.0
        now_s = self.vehicle_time_s
        if now_s is not None:
            age = now_s - capture_s
            if age > self.config.max_frame_age_s:
                self.stats.frames_stale += 1
                return []
            if age < -self.config.max_frame_age_s:
                self.stats.frames_future += 1
                return []
        # Behaviours that read the image themselves (gcs.behaviours.avoidance: every
        # obstacle, not only the largest patch) get each frame that passed the age checks.
        # A raw hook returning True has consumed the frame (its own vision and estimates):
        # the pipeline's vision stage is skipped and the frame drives a fresh tick; the
        # next setpoint sent (this tick's, or the next ATTITUDE tick's when the schedule
        # has just sent one) closes the frame's latency loop.
        raw = self._hooks.raw_frames
        if raw is not None and raw.observe_raw_frame(frame, self.vision.spec) is True:
            self.stats.frames_processed += 1
            captured = (None if self.clock_map is None else
                        self.clock_map.local_s_from_time_boot_ms(frame.capture_time_boot_ms))
            self.latency.frame_received(local_s, captured)
            out = self._tick(fresh=True)
            if not self.modes.in_command:
                self.latency.frame_unused()
            return out
        try:
            z = self.vision.process(frame)
        except ValueError as exc:
            self.stats.frames_bad += 1
            self.stats.last_error = str(exc)
            return []
        self.stats.frames_processed += 1
        self._observe(frame)
        if z is None:
            self.stats.frames_without_detection += 1
            self.latency.frame_unused()
            return []
        if self.estimator.add_measurement(z) not in _FUSED:
            self.latency.frame_unused()
            return []
        self.stats.measurements_fused += 1
        captured = (None if self.clock_map is None
                    else self.clock_map.local_s_from_time_boot_ms(frame.capture_time_boot_ms))
        self.latency.frame_received(local_s, captured)
        out = self._tick(fresh=True)
        if not any(m.get_type() == "SET_ATTITUDE_TARGET" for m in out):
            # Not in command, or the behaviour had nothing new: this frame closes no loop.
            self.latency.frame_unused()
        return out

    def _observe(self, frame: ReceivedFrame) -> None:
        """Hand the frame's detection to a `FrameObserver` behaviour."""
        behaviour = self._hooks.frames
        if behaviour is None:
            return
        roll, pitch, yaw = euler_from_quaternion(frame.attitude_q)
        pos = frame.position
        behaviour.observe_frame(FrameObservation(
            frame.capture_time_boot_ms / 1000.0, self.vision.spec, roll, pitch, yaw, pos.lat_rad,
            pos.lon_rad, pos.relative_alt_m, self.vision.last_blob))

    # -- control -------------------------------------------------------------------------

    def inputs(self) -> BehaviourInputs | None:
        """What a behaviour would see now (None before the vehicle time and limits are known)."""
        if self.vehicle_time_s is None or self.limits is None:
            return None
        return BehaviourInputs(self.vehicle_time_s, self.telemetry.snapshot(),
                               self.estimator.estimate(), self.limits)

    def _tick(self, fresh: bool) -> list[Any]:
        inputs = self.inputs()
        if inputs is None:
            return []
        out, _ = self._update_modes(inputs)
        if self.streaming and self.schedule.due(inputs.time_s, fresh):
            setpoint = (self.safety.climb_setpoint(inputs.time_s, inputs.limits)
                        if self.safety.climbing else self.behaviour.step(inputs))
            if setpoint is not None:
                clamped = clamp_setpoint(setpoint, inputs.limits)
                t_ms = round(inputs.time_s * 1000.0)
                out.append(attitude_target(clamped, t_ms, self.config.target_system))
                self.stats.setpoints_sent += 1
                self._setpoint_times[-1].append(inputs.time_s)
            elif self._hooks.one_shot is not None and self._hooks.one_shot.finished:
                # A one-shot behaviour that ended in this step hands back on this tick, not
                # on the next one a setpoint period later.
                out.extend(self._update_modes(inputs)[0])
        return out

    def _update_modes(self, inputs: BehaviourInputs) -> tuple[list[Any], bool]:
        """Advance the ModeManager: (mode commands to send, whether GUIDED was just asked).

        The safety floor (gcs.safety_floor) comes between the behaviour and the mode manager:
        command is taken only when its gate allows, and let go when its floor trips."""
        wants = (not self._stopping and not self.operator_hold
                 and self.behaviour.wants_command(inputs))
        telemetry = inputs.telemetry
        safety = self.safety
        reason = ""
        if not wants:
            safety.let_go()
        elif safety.blocked:
            wants = False
        elif self.modes.state is CommandState.AUTOPILOT:
            wants = safety.may_take_command(inputs.time_s, telemetry)
        elif self.streaming:
            reporter = self._hooks.progress
            signal = None if reporter is None else reporter.progress()
            trip = safety.check(inputs.time_s, telemetry, signal)
            if trip is not None and trip.action == "handback":
                wants = False
                reason = f"safety_floor: {trip.reason}"
        was_in_command = self.modes.in_command
        out, events = self.modes.update(inputs.time_s, wants, telemetry.mode_name)
        self.stats.mode_commands_sent += len(out)
        taking = False
        for event in events:
            if event.kind in ("override", "handback") and was_in_command:
                self.behaviour.hand_back(inputs, reason or event.kind)
            if (event.kind == "request" and event.mode == GUIDED
                    and event.detail != "retry"):
                # The stream starts with the GUIDED request, not its confirmation: ArduPlane
                # ignores attitude targets outside GUIDED, so the early ones are harmless,
                # and the one sent right behind DO_SET_MODE is there the moment the mode
                # changes -- no guided loiter in the ~1 s before the HEARTBEAT confirms it.
                taking = True
                safety.start(inputs.time_s, telemetry)
                self.schedule.reset()
                self._setpoint_times.append([])
        return out, taking

    @property
    def streaming(self) -> bool:
        """True while setpoints stream: GUIDED requested (not yet confirmed) or in command."""
        return self.modes.state in (CommandState.REQUESTING, CommandState.IN_COMMAND)

    def replace_behaviour(self, behaviour: Behaviour, reason: str = "operator") -> list[Any]:
        """Install `behaviour` in place of the current one, now (vehicle time); the messages
        to send (DO_SET_MODE AUTO when the old one held or was taking command).

        The old behaviour gets ``hand_back(inputs, reason)`` if it was streaming setpoints;
        the mode manager requests AUTO and the new behaviour may take command (GUIDED) once
        the HEARTBEAT shows the autopilot back in its own mode. Deterministic: a function of
        the messages consumed so far, so `gcs replay` reproduces the switch when the tlog
        records where it happened (gcs.behaviour_switch).
        """
        t = self.vehicle_time_s or 0.0
        was_streaming = self.streaming
        out: list[Any] = []
        if was_streaming:
            out, _ = self.modes.release(t, reason)
        inputs = self.inputs()
        if was_streaming and inputs is not None:
            self.behaviour.hand_back(inputs, reason)
        self.stats.mode_commands_sent += len(out)
        self.behaviour = behaviour
        return out

    def release(self, reason: str = "shutdown") -> list[Any]:
        """Hand control back to the autopilot now: the AUTO request to send (if we held or
        asked for GUIDED)."""
        self._stopping = True
        t = self.vehicle_time_s or 0.0
        out, _ = self.modes.release(t, reason)
        inputs = self.inputs()
        if out and inputs is not None:
            self.behaviour.hand_back(inputs, reason)
        self.stats.mode_commands_sent += len(out)
        return out

    def note_sent(self, messages: list[Any], sent_local_s: float) -> None:
        """The daemon sent `messages` at `sent_local_s`: closes latency loops."""
        if any(m.get_type() == "SET_ATTITUDE_TARGET" for m in messages):
            self.latency.setpoint_sent(sent_local_s)

    # -- figures -------------------------------------------------------------------------

    def setpoint_rate_hz(self) -> float | None:
        """Setpoints per vehicle second over the stretches in command (None: too few)."""
        count = sum(max(len(s) - 1, 0) for s in self._setpoint_times)
        span = sum(s[-1] - s[0] for s in self._setpoint_times if len(s) > 1)
        return count / span if span > 0.0 else None

    def mode_events(self) -> list[dict[str, object]]:
        return [{"time_s": e.time_s, "kind": e.kind, "mode": e.mode, "detail": e.detail}
                for e in self.modes.events]
