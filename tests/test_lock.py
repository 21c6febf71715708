"""Pinned installs: the locks agree with pyproject.toml, the environment holds what they pin, and
the project's environment has one OpenCV (tools/lock.py, `make lock`)."""

from __future__ import annotations

import importlib.metadata
import importlib.util
import subprocess
import sys
from pathlib import Path
from types import ModuleType

from packaging.utils import canonicalize_name

ROOT = Path(__file__).resolve().parents[1]


def _lock_module() -> ModuleType:
    spec = importlib.util.spec_from_file_location("project_lock", ROOT / "tools" / "lock.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses resolve their module by name
    spec.loader.exec_module(module)
    return module


lock = _lock_module()


def test_both_locks_agree_with_pyproject() -> None:
    for spec in lock.project_specs():
        assert lock.disagreements(spec) == [], spec.name


def test_an_edited_requirement_without_a_new_lock_is_caught(tmp_path: Path) -> None:
    text = (ROOT / "pyproject.toml").read_text(encoding="utf-8")
    edited = text.replace('"numpy>=1.26"', '"numpy>=99"')
    assert edited != text
    (tmp_path / "pyproject.toml").write_text(edited, encoding="utf-8")
    project, _ = lock.project_specs(tmp_path / "pyproject.toml")
    problems = lock.disagreements(project)
    assert any("other requirements" in p for p in problems)
    assert any(p.startswith("numpy==") and "outside" in p for p in problems)


def test_an_unpinned_requirement_is_caught(tmp_path: Path) -> None:
    text = (ROOT / "pyproject.toml").read_text(encoding="utf-8")
    edited = text.replace('"numpy>=1.26",', '"numpy>=1.26",\n    "left-pad-for-python>=1",')
    (tmp_path / "pyproject.toml").write_text(edited, encoding="utf-8")
    project, _ = lock.project_specs(tmp_path / "pyproject.toml")
    assert "left-pad-for-python is not pinned in constraints.txt" in lock.disagreements(project)


def test_the_environment_holds_exactly_the_locked_versions() -> None:
    _, pins = lock.read_lock(lock.PROJECT_LOCK)
    installed = {canonicalize_name(d.metadata["Name"]): d.version
                 for d in importlib.metadata.distributions()}
    wrong = {name: (version, installed.get(name)) for name, version in pins.items()
             if installed.get(name) != version}
    assert wrong == {}, "installed versions differ from constraints.txt: `make venv` after a lock"


def test_the_project_environment_has_one_cv2_provider_the_headless_one() -> None:
    providers = sorted(
        canonicalize_name(d.metadata["Name"]) for d in importlib.metadata.distributions()
        if any(str(f).startswith("cv2/") for f in (d.files or ())))
    assert providers == ["opencv-python-headless"]


def test_mavproxy_lives_in_its_own_locked_tool_environment() -> None:
    python = ROOT / ".tools" / "mavproxy" / "bin" / "python"
    assert python.exists(), "`make mavproxy` installs MAVProxy's tool environment"
    frozen = subprocess.run([str(python), "-m", "pip", "freeze", "--all"], check=True,
                            capture_output=True, text=True).stdout
    installed = {canonicalize_name(n): v for n, _, v in
                 (line.partition("==") for line in frozen.splitlines() if "==" in line)}
    _, pins = lock.read_lock(lock.MAVPROXY_LOCK)
    assert installed.get("mavproxy") == pins["mavproxy"]
    assert {n: installed.get(n) for n in pins if installed.get(n) != pins[n]} == {}
