"""Pluggable ground-station behaviours: what flies the aircraft while the daemon is in command.

A behaviour is a small object with no I/O: every control tick the pipeline hands it a
`BehaviourInputs` (vehicle-clock time, the latest telemetry, the range/bearing estimate and the
vehicle's attitude limits). `wants_command` says whether it wants the aircraft now (the
pipeline then switches the autopilot to GUIDED); while the pipeline holds command it calls
`step`, whose `AttitudeSetpoint` (or None: nothing new) is clamped and streamed; when
`wants_command` turns False, or the pilot takes the aircraft away, the pipeline calls
`hand_back` and returns the autopilot to AUTO. `report` gives the behaviour's figures for the
flight report.

Optional hooks are explicit Protocols, checked with isinstance: `FrameObserver`,
`RawFrameObserver`, `DistanceObserver`, `ProgressReporter` and `FloorAware` (the pipeline and
its safety floor), `MissionPlanner` (the daemon's mission uploads), `TargetTaker` (the operator's
track_target command), `OneShot` (a behaviour that ends on its own: the pipeline and the
operator's start), `PriorMapUser` and `ReportWriter` (the flight test, `flighttest.fly`);
gcs.behaviours.interface defines them.

Behaviours are created by name from the `[gcs]` table (`gcs.config_schema.GcsConfig`) through
`BEHAVIOURS`: a guidance law plugs in with ``register_behaviour("single_obstacle", factory)``
where the factory maps the table (its `gains` and `steps`) onto the law's own frozen config.
"""

from __future__ import annotations

import difflib
from collections.abc import Callable, Mapping

from gcs.behaviours.avoidance import BEHAVIOUR_CLASSES as AVOIDANCE_CLASSES
from gcs.behaviours.interface import (
    Behaviour,
    BehaviourHooks,
    BehaviourInputs,
    DistanceObservation,
    DistanceObserver,
    FloorAware,
    FrameObservation,
    FrameObserver,
    IdleBehaviour,
    MissionPlanner,
    MissionReader,
    OneShot,
    PriorMapUser,
    ProgressReporter,
    RawFrameObserver,
    ReportWriter,
    TargetTaker,
)
from gcs.behaviours.laser_avoidance import LASER_BEHAVIOURS
from gcs.behaviours.step_response import StepResponseBehaviour
from gcs.behaviours.tracking import TrackingBehaviour
from gcs.config_schema import GcsConfig

BehaviourFactory = Callable[[GcsConfig], Behaviour]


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


_BUILTINS: dict[str, BehaviourFactory] = {
    "step_response": StepResponseBehaviour.from_config, **AVOIDANCE_CLASSES,
    "track_target": TrackingBehaviour.from_config, **LASER_BEHAVIOURS}
for _name, _factory in _BUILTINS.items():
    register_behaviour(_name, _factory)

__all__ = ["BEHAVIOURS", "Behaviour", "BehaviourFactory", "BehaviourHooks",
           "BehaviourInputs",
           "DistanceObservation", "DistanceObserver", "FloorAware", "FrameObservation",
           "FrameObserver",
           "IdleBehaviour", "MissionPlanner", "MissionReader", "OneShot", "PriorMapUser",
           "ProgressReporter", "RawFrameObserver",
           "ReportWriter", "TargetTaker", "behaviour_names", "create_behaviour",
           "register_behaviour"]
