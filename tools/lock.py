"""Pinned installs: write the lock files, or check them against pyproject.toml.

The project's environment (`.venv`) is installed with ``pip install -c constraints.txt``; MAVProxy,
a test-only client whose dependencies include the GUI build of OpenCV, lives in a tool environment
of its own (`.tools/mavproxy`) pinned by ``constraints-mavproxy.txt``, so that the project's
environment holds exactly one ``cv2`` provider, the headless one.

    python tools/lock.py write     # resolve afresh in throw-away venvs, rewrite both lock files
    python tools/lock.py check     # exit 1 when pyproject.toml and the locks disagree

Each lock begins with a line ``# inputs-sha256: ...``: the digest of the requirements it was
resolved from (the dependencies and extras of pyproject.toml, or the tool requirement). `check`
recomputes it, and also checks that every requirement is pinned at a version its specifier
admits, so an edit of pyproject.toml without ``make lock`` fails the tests.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import subprocess
import sys
import tempfile
import tomllib
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = ROOT / "pyproject.toml"
PROJECT_LOCK = ROOT / "constraints.txt"
MAVPROXY_LOCK = ROOT / "constraints-mavproxy.txt"
DIGEST_PREFIX = "# inputs-sha256: "
# Packaging tools are pinned too (pip freeze --all), so the build of the editable install and the
# installer itself are the versions CI passed with.
BOOTSTRAP = ("pip", "setuptools", "wheel")


@dataclass(frozen=True)
class LockSpec:
    """One environment: the requirements it is resolved from and the file that pins it."""

    name: str
    requirements: tuple[str, ...]
    lock_path: Path
    install_args: tuple[str, ...]


def project_specs(pyproject: Path = PYPROJECT) -> tuple[LockSpec, LockSpec]:
    """The two environments named by pyproject.toml: the project with its test and bench extras,
    and MAVProxy's tool environment (``[tool.uav-gcs-companion] test-tools``)."""
    data = tomllib.loads(pyproject.read_text(encoding="utf-8"))
    project = data["project"]
    extras = project.get("optional-dependencies", {})
    reqs = [*project.get("dependencies", [])]
    for extra in sorted(extras):
        reqs.extend(extras[extra])
    tools = data.get("tool", {}).get("uav-gcs-companion", {}).get("test-tools", [])
    return (
        LockSpec("project", tuple(reqs), PROJECT_LOCK, (".[" + ",".join(sorted(extras)) + "]",)),
        LockSpec("mavproxy", tuple(tools), MAVPROXY_LOCK, tuple(tools)),
    )


def inputs_digest(requirements: Iterable[str]) -> str:
    """sha256 of the requirements as a sorted, normalised JSON list."""
    normalised = sorted(str(Requirement(r)) for r in requirements)
    return hashlib.sha256(json.dumps(normalised).encode()).hexdigest()


def read_lock(path: Path) -> tuple[str | None, dict[str, str]]:
    """(recorded digest, {canonical name: pinned version}) of a lock file."""
    digest: str | None = None
    pins: dict[str, str] = {}
    for raw in path.read_text(encoding="utf-8").splitlines():
        line = raw.strip()
        if line.startswith(DIGEST_PREFIX):
            digest = line.removeprefix(DIGEST_PREFIX).strip()
        if not line or line.startswith("#"):
            continue
        name, sep, version = line.partition("==")
        if not sep:
            raise ValueError(f"{path.name}: not a name==version pin: {raw!r}")
        pins[canonicalize_name(name.split("[")[0])] = version.split(";")[0].strip()
    return digest, pins


def disagreements(spec: LockSpec) -> list[str]:
    """Why `spec`'s lock does not match its requirements; empty when it does."""
    if not spec.lock_path.exists():
        return [f"{spec.lock_path.name} is missing"]
    digest, pins = read_lock(spec.lock_path)
    problems = []
    if digest != inputs_digest(spec.requirements):
        problems.append(f"{spec.lock_path.name} was resolved from other requirements than "
                        f"pyproject.toml now states")
    for text in spec.requirements:
        req = Requirement(text)
        if req.marker is not None and not req.marker.evaluate():
            continue
        pinned = pins.get(canonicalize_name(req.name))
        if pinned is None:
            problems.append(f"{req.name} is not pinned in {spec.lock_path.name}")
        elif not req.specifier.contains(pinned, prereleases=True):
            problems.append(f"{req.name}=={pinned} in {spec.lock_path.name} is outside "
                            f"pyproject's {req.specifier}")
    return problems


def resolve(spec: LockSpec, python: str) -> list[str]:
    """Install `spec` unpinned into a throw-away venv and return its frozen pins."""
    with tempfile.TemporaryDirectory(prefix=f"lock-{spec.name}-") as tmp:
        venv = Path(tmp) / "venv"
        subprocess.run([python, "-m", "venv", str(venv)], check=True)
        pip = [str(venv / "bin" / "python"), "-m", "pip"]
        subprocess.run([*pip, "install", "--quiet", "--upgrade", *BOOTSTRAP], check=True)
        subprocess.run([*pip, "install", "--quiet", *spec.install_args], check=True, cwd=ROOT)
        subprocess.run([*pip, "check"], check=True)
        frozen = subprocess.run([*pip, "freeze", "--all", "--exclude-editable"], check=True,
                                capture_output=True, text=True).stdout.splitlines()
    own = canonicalize_name("uav-gcs-companion")
    return sorted((line for line in frozen
                   if line and not line.startswith("#") and "==" in line
                   and canonicalize_name(line.split("==")[0]) != own),
                  key=lambda line: canonicalize_name(line.split("==")[0]))


def write(spec: LockSpec, python: str) -> None:
    pins = resolve(spec, python)
    header = [
        f"# Pinned versions of the {spec.name} environment; written by `make lock`, do not edit.",
        f"# Python {sys.version_info.major}.{sys.version_info.minor} on Linux.",
        f"{DIGEST_PREFIX}{inputs_digest(spec.requirements)}",
    ]
    spec.lock_path.write_text("\n".join([*header, *pins]) + "\n", encoding="utf-8")
    print(f"{spec.lock_path.name}: {len(pins)} pins")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("action", choices=("write", "check"))
    parser.add_argument("--python", default=sys.executable,
                        help="interpreter the throw-away venvs are made with (write)")
    args = parser.parse_args(argv)
    specs = project_specs()
    if args.action == "write":
        for spec in specs:
            write(spec, args.python)
        return 0
    problems = [p for spec in specs for p in disagreements(spec)]
    for p in problems:
        print(f"lock: {p}; run `make lock`", file=sys.stderr)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
