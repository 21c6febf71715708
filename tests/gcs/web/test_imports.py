"""The web view never imports the simulator (the daemon must load without it); what only a
simulation knows comes in as a WebScene."""

from __future__ import annotations

from pathlib import Path

from tests.test_import_rules import imported_packages

ROOT = Path(__file__).resolve().parents[3]


def test_the_web_package_never_imports_sitl() -> None:
    offenders = {str(p.relative_to(ROOT)) for p in sorted((ROOT / "gcs/web").rglob("*.py"))
                 if "sitl" in imported_packages(p)}
    assert offenders == set()


def test_the_page_loads_nothing_from_the_internet() -> None:
    for page in (ROOT / "gcs/web/static").iterdir():
        text = page.read_text(encoding="utf-8")
        assert "http://" not in text and "https://" not in text.replace(
            'location.protocol === "https:"', ""), page.name
