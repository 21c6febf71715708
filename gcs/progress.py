"""Progress bars for the long commands (`gcs sweep`, the sweeps in bench/): tqdm on stderr,
shown only to a person watching -- stdout is a terminal and ``--json`` was not asked for -- so
a log, a pipe or a JSON consumer sees nothing of them.
"""

from __future__ import annotations

import sys
from collections.abc import Iterable, Iterator
from typing import Any, TextIO, TypeVar

from tqdm import tqdm

T = TypeVar("T")


def progress_shown(quiet: bool = False, stdout: TextIO | None = None) -> bool:
    """True when a bar is wanted: not `quiet` (``--json``) and stdout is a terminal."""
    stream = sys.stdout if stdout is None else stdout
    return not quiet and bool(getattr(stream, "isatty", lambda: False)())


def progress_bar(total: int, desc: str, quiet: bool = False, unit: str = "run") -> Any:
    """A tqdm bar of `total` steps (disabled, and silent, unless `progress_shown`)."""
    return tqdm(total=total, desc=desc, unit=unit, file=sys.stderr,
                disable=not progress_shown(quiet))


def tracked(items: Iterable[T], total: int, desc: str, quiet: bool = False,
            unit: str = "run") -> Iterator[T]:
    """`items`, one bar step per item as it is consumed."""
    with progress_bar(total, desc, quiet, unit) as bar:
        for item in items:
            yield item
            bar.update(1)
