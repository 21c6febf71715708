"""A stalled browser never holds up the server: each WebSocket client's queue is bounded and
drops its oldest message, counted, when full."""

from __future__ import annotations

from typing import Any

from gcs.web.server import CLIENT_QUEUE, WebStats, _Client


def test_a_full_client_queue_drops_the_oldest_messages() -> None:
    stats = WebStats()
    ws: Any = object()  # never sent to: the client's sender task is not running
    client = _Client(ws, stats)
    for i in range(CLIENT_QUEUE + 5):
        client.offer(str(i))  # never waits
    assert client.queue.qsize() == CLIENT_QUEUE
    assert stats.ws_messages_dropped == 5
    assert client.queue.get_nowait() == "5"  # the newest CLIENT_QUEUE remain, in order
