"""Ending a part's background tasks when it shuts down: each one cancelled and waited for until
it has ended, whatever it did with the cancellation."""

from __future__ import annotations

import asyncio
from collections.abc import Iterable
from typing import Any

RECANCEL_S = 0.5
"""How long a cancelled task may run on before it is cancelled again."""


async def cancel_and_wait(tasks: Iterable[asyncio.Future[Any]],
                          recancel_s: float = RECANCEL_S) -> None:
    """Cancel `tasks` and return once every one of them has ended, cancelling again, every
    `recancel_s`, those still running.

    One cancel is not always enough on Python 3.11: `asyncio.wait_for` can lose it to a future
    that completes at the same moment (CPython gh-86296), and a TaskGroup raises its child's
    error in its place. A supervisor that takes that error for a failed session reconnects,
    and a shutdown that awaited it once would wait for ever. The tasks' own errors are
    retrieved and dropped, as a shutdown has no one to give them to; a cancellation of the
    caller is not swallowed (`asyncio.wait` passes it on)."""
    tasks = list(tasks)
    pending = {task for task in tasks if not task.done()}
    while pending:
        for task in pending:
            task.cancel()
        _, pending = await asyncio.wait(pending, timeout=recancel_s)
    for task in tasks:
        if not task.cancelled():
            task.exception()


__all__ = ["RECANCEL_S", "cancel_and_wait"]
