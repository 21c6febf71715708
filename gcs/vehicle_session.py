"""What the daemon keeps for one vehicle (`VehicleSession`), shared by the daemon and its MQTT
side."""

from __future__ import annotations

from dataclasses import dataclass

from gcs.behaviours import Behaviour
from gcs.pipeline import Pipeline


@dataclass
class VehicleSession:
    """Everything the daemon keeps for one vehicle: its pipeline and behaviour (nothing of it
    is shared with another vehicle's session)."""

    system_id: int
    behaviour: Behaviour
    pipeline: Pipeline
    limits_read: bool = False
    handed_back: bool | None = None
    events_logged: int = 0
    safety_logged: int = 0
    missions_started: bool = False
