"""The ``[gcs]`` table: which behaviour the daemon flies, its gains and scripted steps.

The same table is a daemon config file's ``[gcs]`` section (`gcs.config`), an operator's
behaviour switch (`gcs.behaviour_switch`), and a scenario's ``[gcs]`` section when the flight
test flies it (`flighttest.scenario`); all read it with `wireformat.dataclass_loader`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from wireformat.dataclass_loader import between


@dataclass(frozen=True)
class GcsStepConfig:
    """[[gcs.steps]]: one scripted attitude setpoint, held for hold_s (vehicle clock)."""

    hold_s: float = field(metadata=between(0.0, 3600.0, open_low=True))
    roll_deg: float = field(default=0.0, metadata=between(-80.0, 80.0))
    pitch_deg: float = field(default=0.0, metadata=between(-45.0, 45.0))


@dataclass(frozen=True)
class GcsConfig:
    """[gcs]: what the ground-station daemon flies (a config file's or a scenario's [gcs] table).

    behaviour names an entry of gcs.behaviours' registry ("none" = only watch); gains are
    the behaviour's named numbers; steps its scripted setpoints (step_response); the
    behaviour may take command from start_s on the vehicle clock. The SITL skips this
    section.
    """

    behaviour: str = "none"
    start_s: float = field(default=0.0, metadata=between(0.0, None))
    setpoint_rate_hz: float = field(default=25.0, metadata=between(10.0, 50.0))
    gains: dict[str, float] = field(default_factory=dict)
    steps: list[GcsStepConfig] = field(default_factory=list)
