"""Run independent Monte Carlo tasks on Dask: a local process cluster, or a given scheduler.

`map_tasks(func, items)` returns [func(item) for item in items] in order.  By default it starts
a dask.distributed LocalCluster of single-threaded worker processes bound to 127.0.0.1 (no
dashboard) and stops it afterwards; with `scheduler="tcp://host:8786"` it submits to that
existing cluster instead, so a campaign grows past one machine without code changes.
`workers=0` runs in this process (debugging, profiling).  Knows nothing about what it runs.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Sequence
from typing import Any


def map_tasks(
    func: Callable[[Any], Any],
    items: Sequence[Any],
    *,
    scheduler: str | None = None,
    workers: int = 2,
    progress: str | None = None,
    quiet: bool = False,
    on_result: Callable[[int, Any], None] | None = None,
) -> list[Any]:
    """[func(item) for item in items], computed on Dask (see the module docstring); with
    `progress` (its label) a bar on a terminal unless `quiet` (gcs.progress).

    on_result(index, result) is called as each task finishes (completion order): results
    streamed to a file, for instance."""
    if workers < 0:
        raise ValueError(f"workers must be >= 0, got {workers}")
    if progress is not None:
        from gcs.progress import progress_bar

        with progress_bar(len(items), progress, quiet) as bar:
            def step(index: int, result: Any) -> None:
                bar.update(1)
                if on_result is not None:
                    on_result(index, result)

            return _map_tasks(func, items, scheduler, workers, step)
    return _map_tasks(func, items, scheduler, workers, on_result)


def _map_tasks(func: Callable[[Any], Any], items: Sequence[Any], scheduler: str | None,
               workers: int, on_result: Callable[[int, Any], None] | None) -> list[Any]:
    if scheduler is None and workers == 0:
        out = []
        for i, item in enumerate(items):
            out.append(func(item))
            if on_result is not None:
                on_result(i, out[-1])
        return out
    # dask.distributed is untyped; imported lazily so that workers=0 needs no Dask at all.
    distributed: Any = importlib.import_module("dask.distributed")
    Client, LocalCluster = distributed.Client, distributed.LocalCluster

    def gather(client: Any) -> list[Any]:
        futures = client.map(func, list(items), pure=False)
        if on_result is None:
            return list(client.gather(futures))
        index = {f.key: i for i, f in enumerate(futures)}
        results: list[Any] = [None] * len(futures)
        for future in distributed.as_completed(futures):
            i = index[future.key]
            results[i] = future.result()
            on_result(i, results[i])
        return results

    if scheduler is not None:
        with Client(scheduler) as client:
            return gather(client)
    with (
        LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
        ) as cluster,
        Client(cluster) as client,
    ):
        return gather(client)
