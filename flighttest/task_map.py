"""Independent tasks mapped over Dask: the one mapper of the sweeps (`gcs sweep`, the tracking
sweep) and of the Monte Carlo benches in bench/.

`map_tasks(func, items, scheduler=..., workers=...)` returns [func(item) for item in items] in
order. With no scheduler it starts a dask.distributed LocalCluster of `workers` single-threaded
worker processes bound to 127.0.0.1 (no dashboard) and stops it afterwards; with
``scheduler="tcp://host:8786"`` it submits to that existing cluster instead, so a campaign grows
past one machine without code changes; ``workers=0`` runs in this process (debugging,
profiling) and needs no Dask at all. It knows nothing about what it runs.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Sequence
from typing import Any

QUIET_CLUSTER_CONFIG: dict[str, object] = {
    "distributed.worker.profile.enabled": False,
    "distributed.admin.system-monitor.gil.enabled": False,
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.system-monitor.interval": "5s",
    "distributed.worker.memory.monitor-interval": "2s",
}
"""Dask settings of the clusters map_tasks starts (and of its client). By default a worker
samples its task thread's stack every 10 ms for the dashboard's profile, checks its event loop
every 20 ms, and its nanny polls memory every 100 ms: measured in a worker of this machine
with a CPU-bound task, the other threads of the process burned 11-18 % of the task's CPU time
(0.4 s in 3 s), and 2-3 % with these settings. A sweep needs none of it (no dashboard); the
memory limit still holds, checked every 2 s. For `dask worker` processes of a campaign, the
same keys go in their environment (docs/performance.md)."""

ResultSink = Callable[[int, Any], None]
"""on_result(index, result): called as each task finishes, in completion order."""


def map_tasks(func: Callable[[Any], Any], items: Sequence[Any], *, scheduler: str | None,
              workers: int, on_result: ResultSink | None = None) -> list[Any]:
    """[func(item) for item in items] on Dask (module docstring). on_result(index, result) is
    called as each task finishes (in completion order), so a long campaign leaves its results
    behind (a file of runs, a progress bar: `gcs.progress.progress_bar`)."""
    if workers < 0:
        raise ValueError(f"--workers must be >= 0, got {workers}")
    if scheduler is None and workers == 0:
        out = []
        for i, item in enumerate(items):
            out.append(func(item))
            if on_result is not None:
                on_result(i, out[-1])
        return out
    # dask.distributed is untyped; imported lazily so that workers=0 needs no Dask at all.
    distributed: Any = importlib.import_module("dask.distributed")
    config: Any = importlib.import_module("dask.config")

    def gather(client: Any) -> list[Any]:
        futures = client.map(func, list(items), pure=False)
        index = {f.key: i for i, f in enumerate(futures)}
        results: list[Any] = [None] * len(futures)
        for future in distributed.as_completed(futures):
            i = index[future.key]
            results[i] = future.result()
            if on_result is not None:
                on_result(i, results[i])
        return results

    with config.set(QUIET_CLUSTER_CONFIG):
        if scheduler is not None:
            with distributed.Client(scheduler) as client:
                return gather(client)
        with (distributed.LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                       host="127.0.0.1", dashboard_address=None) as cluster,
              distributed.Client(cluster) as client):
            return gather(client)
