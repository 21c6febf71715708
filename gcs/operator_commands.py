"""The daemon's operator commands: the behaviour and mission commands of `gcs.mqtt_commands`
and the task allocation's (`gcs.allocation_commands`, whose argument schemas live with it)."""

from __future__ import annotations

from gcs.allocation_commands import allocation_command_specs
from gcs.mqtt_commands import BUILTIN_COMMANDS, CommandRegistry


def default_registry() -> CommandRegistry:
    """A fresh registry with the operator commands of the daemon."""
    registry = CommandRegistry()
    for spec in (*BUILTIN_COMMANDS, *allocation_command_specs()):
        registry.register(spec)
    return registry
