"""The page works on a field laptop with no internet. (That the web view, like all of gcs, never
imports the simulator is tests/test_import_rules.py's gcs row.)"""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]


def test_the_page_loads_nothing_from_the_internet() -> None:
    for page in (ROOT / "gcs/web/static").iterdir():
        text = page.read_text(encoding="utf-8")
        assert "http://" not in text and "https://" not in text.replace(
            'location.protocol === "https:"', ""), page.name
