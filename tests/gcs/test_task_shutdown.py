"""Ending background tasks at shutdown (gcs.task_shutdown.cancel_and_wait)."""

from __future__ import annotations

import asyncio
import contextlib
import gc
import warnings

import pytest

from gcs.task_shutdown import cancel_and_wait


async def test_a_task_that_swallows_its_first_cancel_is_cancelled_again_and_ends() -> None:
    cancels = {"n": 0}

    async def stubborn() -> None:
        while True:
            try:
                await asyncio.sleep(3600)
            except asyncio.CancelledError:
                cancels["n"] += 1
                if cancels["n"] >= 2:
                    raise

    task = asyncio.create_task(stubborn())
    await asyncio.sleep(0)
    await asyncio.wait_for(cancel_and_wait([task], recancel_s=0.05), 5.0)
    assert task.cancelled() and cancels["n"] == 2


async def test_errors_and_finished_tasks_are_taken_without_a_raise_or_a_warning() -> None:
    async def fails() -> None:
        raise RuntimeError("broken at shutdown")

    failed = asyncio.create_task(fails())
    finished = asyncio.create_task(asyncio.sleep(0))
    running = asyncio.create_task(asyncio.sleep(3600))
    await asyncio.sleep(0.01)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        await cancel_and_wait([failed, finished, running])
        del failed
        gc.collect()
    assert running.cancelled() and finished.done() and not finished.cancelled()
    assert not [w for w in caught if "never retrieved" in str(w.message)]


async def test_the_callers_own_cancel_is_passed_on() -> None:
    released = asyncio.Event()

    async def deaf_until_released() -> None:
        while not released.is_set():
            with contextlib.suppress(asyncio.CancelledError):
                await released.wait()

    inner = asyncio.create_task(deaf_until_released())
    await asyncio.sleep(0)
    outer = asyncio.create_task(cancel_and_wait([inner], recancel_s=0.05))
    await asyncio.sleep(0.2)
    assert not outer.done()  # still cancelling the deaf task
    outer.cancel()
    with pytest.raises(asyncio.CancelledError):
        await outer
    released.set()
    await inner
