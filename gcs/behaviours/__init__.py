"""Pluggable ground-station behaviours: what flies the aircraft while the daemon is in command.

A behaviour is a small object with no I/O: every control tick the pipeline hands it a
`BehaviourInputs` (vehicle-clock time, the latest telemetry, the range/bearing estimate and the
vehicle's attitude limits). `wants_command` says whether it wants the aircraft now (the
pipeline then switches the autopilot to GUIDED); while the pipeline holds command it calls
`step`, whose `AttitudeSetpoint` (or None: nothing new) is clamped and streamed; when
`wants_command` turns False, or the pilot takes the aircraft away, the pipeline calls
`hand_back` and returns the autopilot to AUTO. `report` gives the behaviour's figures for the
flight report.

Behaviours are created by name from the `[gcs]` table (`sitl.scenario.GcsConfig`) through
`BEHAVIOURS`: a guidance law plugs in with ``register_behaviour("single_obstacle", factory)``
where the factory maps the table (its `gains` and `steps`) onto the law's own frozen config.
"""

from __future__ import annotations

import difflib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Protocol

from gcs.link import AttitudeLimits
from gcs.vehicle_state import Telemetry
from guidance.messages import AttitudeSetpoint
from sitl.scenario import GcsConfig
from vision.camera import CameraSpec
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
    limits; orientation: MAV_SENSOR_ORIENTATION (0 = forward, body x); telemetry: the
    latest telemetry when the reading arrived (its pose is older than `time_s` by up to a
    telemetry period).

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


class Behaviour(Protocol):
    """The plug-in interface (see the module docstring)."""

    name: str

    def wants_command(self, state: BehaviourInputs) -> bool: ...

    def step(self, inputs: BehaviourInputs) -> AttitudeSetpoint | None: ...

    def hand_back(self, inputs: BehaviourInputs, reason: str) -> None: ...

    def report(self) -> dict[str, object]: ...


BehaviourFactory = Callable[[GcsConfig], Behaviour]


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


_REGISTRY: dict[str, BehaviourFactory] = {"none": IdleBehaviour}


def register_behaviour(name: str, factory: BehaviourFactory) -> None:
    """Make `factory` available as `[gcs] behaviour = name`; ValueError if name is taken."""
    if not name or not name.replace("_", "").isalnum():
        raise ValueError(f"behaviour name must be a non-empty identifier, got {name!r}")
    if name in _REGISTRY and _REGISTRY[name] is not factory:
        raise ValueError(f"behaviour {name!r} is already registered")
    _REGISTRY[name] = factory


def behaviour_names() -> list[str]:
    """The registered behaviour names, sorted."""
    return sorted(_REGISTRY)


BEHAVIOURS: Mapping[str, BehaviourFactory] = _REGISTRY


def create_behaviour(config: GcsConfig) -> Behaviour:
    """The behaviour `config.behaviour` names, built from `config`; ValueError naming an
    unknown behaviour (with the closest known name) or the factory's complaint."""
    factory = _REGISTRY.get(config.behaviour)
    if factory is None:
        close = difflib.get_close_matches(config.behaviour, list(_REGISTRY), n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise ValueError(f"gcs.behaviour: unknown behaviour {config.behaviour!r}{hint}; "
                         f"known: {', '.join(behaviour_names())}")
    return factory(config)


def _register_builtins() -> None:
    from gcs.behaviours.step_response import StepResponseBehaviour

    register_behaviour("step_response", StepResponseBehaviour.from_config)

    from gcs.behaviours.avoidance import BEHAVIOUR_CLASSES

    for avoidance_name, avoidance_class in BEHAVIOUR_CLASSES.items():
        register_behaviour(avoidance_name, avoidance_class)
    from gcs.behaviours.tracking import TrackingBehaviour

    register_behaviour("track_target", TrackingBehaviour.from_config)
    from gcs.behaviours.laser_avoidance import register as register_laser_behaviours

    register_laser_behaviours()


_register_builtins()
