"""The safety benches' front end (flighttest.safety_bench): the examples asked for, the runs
mapped in order with each one reported as it finishes, the per-example summary printed."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from flighttest.safety_bench import (
    append_json_line,
    fly_example,
    parse_safety_args,
    print_example,
    safety_parser,
)

EXAMPLES = ("alpha", "beta")


def _parse(argv: list[str]) -> tuple[Any, list[str]]:
    return parse_safety_args(safety_parser("a bench", "test", EXAMPLES, 7), "test", EXAMPLES,
                             argv)


def test_the_examples_default_to_all_and_a_list_is_read_in_order() -> None:
    args, names = _parse([])
    assert names == ["alpha", "beta"] and args.runs == 7 and args.workers == 2
    assert not args.json and args.seed == 0 and args.scheduler is None
    assert _parse(["--examples", " beta, alpha,", "--json"])[1] == ["beta", "alpha"]


@pytest.mark.parametrize("argv", [["--examples", "gamma"], ["--examples", ","],
                                  ["--runs", "0"], ["--workers", "-1"]])
def test_an_unknown_example_no_example_no_run_or_negative_workers_is_a_usage_error(
        argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_info:
        _parse(argv)
    assert exit_info.value.code == 2
    assert "--examples must name test examples ('alpha', 'beta')" in capsys.readouterr().err


def _square(task: int) -> dict[str, Any]:
    return {"index": task, "square": task * task}


def test_runs_come_back_in_order_each_reported_as_it_finishes(tmp_path: Path) -> None:
    stream = tmp_path / "runs.jsonl"
    seen: list[int] = []

    def finished(index: int, result: dict[str, Any]) -> None:
        seen.append(index)
        append_json_line(stream, result)

    results, wall_s = fly_example("squares", _square, [3, 1, 2], scheduler=None, workers=0,
                                  quiet=True, on_run=finished)
    assert results == [_square(3), _square(1), _square(2)] and wall_s >= 0.0
    assert sorted(seen) == [0, 1, 2]
    lines = [json.loads(line) for line in stream.read_text(encoding="utf-8").splitlines()]
    assert lines == results


def test_the_summary_names_the_percentiles_and_each_worst_run(
        capsys: pytest.CaptureFixture[str]) -> None:
    figures = {"runs": 4, "successes": 3, "success_rate": 0.75, "contacts": 1,
               "clearance_m": {"min": -0.25, "p1": None, "p5": 1.234, "p50": 6.0},
               "required_clearance_m": 4.0,
               "worst_runs": [{"name": "a-0002", "min_clearance_m": -0.25,
                               "failures": ["contact", "goal missed"]},
                              {"name": "a-0003", "seed": 77, "min_clearance_m": 5.0,
                               "failures": []}]}
    print_example("alpha", figures, "; more")
    assert capsys.readouterr().out.splitlines() == [
        "alpha: 3/4 succeeded (75.0 %), 1 contacts; clearance (m) min -0.25 p1 - p5 1.23 "
        "p50 6.00 (required 4.00); more",
        "  worst a-0002: -0.25 m contact; goal missed",
        "  worst a-0003 (seed 77): 5.00 m success",
    ]
