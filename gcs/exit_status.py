"""The exit statuses of the `gcs` command and the error that means "bad input" (status 2),
shared by the command-line face (`gcs.cli`) and the subcommands it starts lazily
(`flighttest.sweep`, `flighttest.tracking_sweep`)."""

from __future__ import annotations

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_BAD_INPUT = 2


class BadInput(Exception):
    """An input problem: message on stderr, exit status 2."""
