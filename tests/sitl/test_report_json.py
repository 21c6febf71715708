"""report.json is strict JSON whatever figures a run produced."""

from __future__ import annotations

import json
import math
from pathlib import Path

from wireformat.report_json import report_json


def test_non_finite_figures_become_null_and_the_text_is_strict_json() -> None:
    report = {"min_clearance_m": math.inf, "rmse": [1.0, math.nan], "nested": {"gap_s": -math.inf},
              "path": Path("/tmp/x"), "count": 3, "ok": True}
    text = report_json(report)

    def refuse(constant: str) -> None:
        raise AssertionError(f"non-standard JSON constant {constant}")

    loaded = json.loads(text, parse_constant=refuse)
    assert loaded == {"min_clearance_m": None, "rmse": [1.0, None], "nested": {"gap_s": None},
                      "path": "/tmp/x", "count": 3, "ok": True}
