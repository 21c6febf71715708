"""The one encoder of every report.json the SITL, the harness and the ground station write."""

from __future__ import annotations

import json
import math
from typing import Any


def finite_or_none(value: float) -> float | None:
    """`value`, or None when it is NaN or infinite (JSON has neither)."""
    return value if math.isfinite(value) else None


def json_ready(value: Any) -> Any:
    """`value` with every non-finite float replaced by None, other objects by their string."""
    if isinstance(value, float):
        return finite_or_none(value)
    if isinstance(value, dict):
        return {str(k): json_ready(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_ready(v) for v in value]
    if value is None or isinstance(value, str | int | bool):
        return value
    return str(value)


def report_json(report: dict[str, Any]) -> str:
    """A report as strict JSON text: non-finite numbers become null, other objects strings, so
    that json.loads in any language reads it (Python's default writes NaN and Infinity)."""
    return json.dumps(json_ready(report), indent=2, allow_nan=False) + "\n"
