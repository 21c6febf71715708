"""The one Dask mapper of the sweeps and the benches (flighttest.task_map): results in the
order of the items, every result handed to on_result once, in this process or on a local
cluster of worker processes."""

from __future__ import annotations

from typing import Any

import pytest

from flighttest.task_map import QUIET_CLUSTER_CONFIG, map_tasks

ITEMS = [-3, 1, -4, 1, -5, 9, -2, 6]


@pytest.mark.parametrize("workers", [0, 1])
def test_results_come_back_in_item_order_and_each_reaches_on_result_once(workers: int) -> None:
    seen: list[tuple[int, Any]] = []
    out = map_tasks(abs, ITEMS, scheduler=None, workers=workers,
                    on_result=lambda i, r: seen.append((i, r)))
    assert out == [abs(x) for x in ITEMS]
    assert sorted(seen) == list(enumerate(out))


def test_a_negative_worker_count_is_refused_before_anything_runs() -> None:
    calls: list[int] = []
    with pytest.raises(ValueError, match="--workers must be >= 0"):
        map_tasks(calls.append, ITEMS, scheduler=None, workers=-1)
    assert calls == []


def _worker_config(key: str) -> object:
    import dask.config

    return dask.config.get(key)


def test_the_local_cluster_s_workers_run_without_the_dashboard_s_samplers() -> None:
    keys = list(QUIET_CLUSTER_CONFIG)
    assert map_tasks(_worker_config, keys, scheduler=None, workers=1) == [
        QUIET_CLUSTER_CONFIG[k] for k in keys]
