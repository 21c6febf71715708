"""What the operator-facing parts (MQTT, the web view, the operator commands) use of the daemon,
as a Protocol: they are typed against it, so none of them imports `gcs.daemon`, which builds them
(`gcs.daemon.Daemon` is the one implementation)."""

from __future__ import annotations

from typing import Any, Protocol

from gcs.behaviours import Behaviour
from gcs.config import DaemonConfig
from gcs.config_schema import GcsConfig
from gcs.link import LinkManager, VehicleLink
from gcs.vehicle_session import VehicleSession


class DaemonHealth(Protocol):
    """The daemon's own counters the web view shows (`gcs.daemon.DaemonCounters`)."""

    pipeline_errors: int
    inbox_dropped: int
    last_error: str


class DaemonControl(Protocol):
    """What the MQTT bridge, the web view and the operator commands use of the daemon."""

    config: DaemonConfig
    managers: list[LinkManager]
    sessions: dict[int, VehicleSession]

    @property
    def counters(self) -> DaemonHealth: ...

    @property
    def primary(self) -> VehicleSession | None: ...

    def session(self, system_id: int) -> VehicleSession | None: ...

    def vehicle_link(self, system_id: int) -> VehicleLink | None: ...

    def switch_behaviour(self, system_id: int, gcs: GcsConfig | None, operator_hold: bool,
                         reason: str, handback_mode: str | None = None
                         ) -> Behaviour | None: ...

    def track_target(self, system_id: int, target: Any) -> Any: ...

    def vehicle_report(self, session: VehicleSession) -> dict[str, Any]: ...

    def refusals(self) -> dict[str, int]: ...
