"""The `sitl run` attachment: the ``--mavlink`` endpoints serviced after every step."""


from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Protocol

from sitl.link_figures import link_report
from sitl.lockstep import Lockstep
from sitl.mavlink_transport import (
    Endpoint,
    EndpointUrl,
    parse_endpoint_url,
)
from sitl.mavlink_vehicle import MavlinkVehicle
from sitl.mavlink_vehicle_base import DEFAULT_ORIGIN
from sitl.simulation import Simulation
from vision.geodesy import GeodeticOrigin
from wireformat.signing import signing_key_of


class ServeOptions(Protocol):
    """What the attachment factories read of a run's options (`sitl.cli.RunOptions`, which
    this module cannot import: the command line imports the factories)."""

    @property
    def scenario(self) -> Path: ...

    @property
    def mavlink(self) -> Sequence[str]: ...

    @property
    def sysid(self) -> int: ...

    @property
    def signing_key_file(self) -> Path | None: ...

    @property
    def lockstep(self) -> bool: ...


class MavlinkServer:
    """The `sitl run` attachment: opens the ``--mavlink`` endpoints and services the
    `MavlinkVehicle` after every simulation step."""

    def __init__(self, urls: Iterable[str | EndpointUrl], system_id: int = 1,
                 origin: GeodeticOrigin = DEFAULT_ORIGIN,
                 signing_key: bytes | None = None, lockstep: Lockstep | None = None) -> None:
        self.urls = [u if isinstance(u, EndpointUrl) else parse_endpoint_url(u) for u in urls]
        if not self.urls:
            raise ValueError("MavlinkServer needs at least one endpoint URL")
        self.system_id = system_id
        self.origin = origin
        self.endpoints: list[Endpoint] = []
        self.vehicle: MavlinkVehicle | None = None
        self.signing_key = signing_key
        self.lockstep = lockstep
        self._sim: Simulation | None = None

    def start(self, sim: Simulation) -> None:
        self.vehicle = MavlinkVehicle(sim, system_id=self.system_id, origin=self.origin,
                                      endpoint_links=[u.link for u in self.urls],
                                      signing_key=self.signing_key)
        self.vehicle.lockstep = self.lockstep
        try:
            self.endpoints = [Endpoint(url) for url in self.urls]
        except OSError as exc:
            self.close()
            raise ValueError(f"cannot open MAVLink endpoint: {exc}") from None
        self._sim = sim
        sim.add_step_hook(self._on_step)

    def _stopping(self) -> bool:
        return self._sim is not None and self._sim.stop_reason is not None

    def _on_step(self, time_s: float, state: object) -> None:
        vehicle = self.vehicle
        if vehicle is None:
            return
        for index, endpoint in enumerate(self.endpoints):
            for connection in endpoint.accept():
                vehicle.add_connection(connection, index)
        vehicle.service()
        if self.lockstep is not None:
            self.lockstep.end_step(time_s, vehicle.links, vehicle.read_links, self._stopping)

    def close(self) -> None:
        for endpoint in self.endpoints:
            endpoint.close()
        if self.vehicle is not None:
            for link in self.vehicle.links:
                link.connection.close()
        self.endpoints = []

    def stop(self, sim: Simulation) -> None:
        if self.vehicle is not None:
            extras = sim.report_extras
            extras.update(self.vehicle.counters)
            extras.update(self.vehicle.signing_report())
            extras.update(self.vehicle.setpoints.report())
            extras.update(link_report(self.vehicle.links_seen))
            if self.lockstep is not None:
                extras.update(self.lockstep.counters.as_report())
        self.close()


def mavlink_attachments(sim: Simulation, options: ServeOptions) -> list[MavlinkServer]:
    """An attachment factory serving the MAVLink layer alone: one MavlinkServer for all
    ``--mavlink`` URLs. (`sitl run` uses `sitl.sensor_streams.vehicle_attachments`, which
    builds the same server with the scenario's telemetry delay, then the sensors.)"""
    urls = tuple(options.mavlink)
    if not urls:
        return []
    return [MavlinkServer(urls, system_id=options.sysid,
                          signing_key=signing_key_of(options))]


