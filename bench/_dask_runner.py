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
) -> list[Any]:
    """[func(item) for item in items], computed on Dask (see the module docstring); with
    `progress` (its label) a bar on a terminal unless `quiet` (gcs.progress)."""
    if workers < 0:
        raise ValueError(f"workers must be >= 0, got {workers}")
    if progress is not None:
        from gcs.progress import progress_bar

        with progress_bar(len(items), progress, quiet) as bar:
            return _map_tasks(func, items, scheduler, workers, lambda: bar.update(1))
    return _map_tasks(func, items, scheduler, workers, None)


def _map_tasks(func: Callable[[Any], Any], items: Sequence[Any], scheduler: str | None,
               workers: int, step: Callable[[], object] | None) -> list[Any]:
    if scheduler is None and workers == 0:
        out = []
        for item in items:
            out.append(func(item))
            if step is not None:
                step()
        return out
    # dask.distributed is untyped; imported lazily so that workers=0 needs no Dask at all.
    distributed: Any = importlib.import_module("dask.distributed")
    Client, LocalCluster = distributed.Client, distributed.LocalCluster

    def gather(client: Any) -> list[Any]:
        futures = client.map(func, list(items), pure=False)
        if step is not None:
            for _ in distributed.as_completed(futures):
                step()
        return list(client.gather(futures))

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
