"""The container files: Dockerfile, compose.yaml and the broker config they use.

The image build itself needs a docker daemon; where none answers (this CI machine) that test
is skipped with the reason. The other checks read the files and the repository they refer to.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

yaml = pytest.importorskip("yaml", reason="compose.yaml checks need PyYAML")

ROOT = Path(__file__).resolve().parents[2]
DOCKERFILE = ROOT / "Dockerfile"
COMPOSE = ROOT / "compose.yaml"


def _docker_usable() -> str | None:
    """None when a docker daemon answers, else why not."""
    docker = shutil.which("docker")
    if docker is None:
        return "no docker client installed"
    try:
        probe = subprocess.run([docker, "info", "--format", "{{.ServerVersion}}"],
                               capture_output=True, text=True, timeout=20)
    except (OSError, subprocess.TimeoutExpired) as exc:
        return f"docker info failed: {exc}"
    if probe.returncode != 0:
        return f"no docker daemon reachable: {probe.stderr.strip()[:200]}"
    return None


def _instructions() -> list[tuple[str, str]]:
    text = DOCKERFILE.read_text().replace("\\\n", " ")
    out = []
    for line in text.splitlines():
        line = line.strip()
        if line and not line.startswith("#"):
            word, _, rest = line.partition(" ")
            out.append((word.upper(), rest.strip()))
    return out


def _stages() -> dict[str, list[tuple[str, str]]]:
    """Stage name -> its instructions (FROM included)."""
    stages: dict[str, list[tuple[str, str]]] = {}
    current: list[tuple[str, str]] = []
    for word, rest in _instructions():
        if word == "FROM":
            current = []
            stages[rest.split()[-1] if " AS " in rest.upper() else rest] = current
        current.append((word, rest))
    return stages


def test_dockerfile_is_slim_python_non_root_with_gcs_entry_point() -> None:
    instructions = _instructions()
    assert instructions[0] == ("FROM", "python:3.11-slim AS base")
    stages = _stages()
    assert list(stages)[-1] == "daemon"  # the default target is the daemon-only image
    for name in ("sim", "daemon"):
        users = [rest for word, rest in stages[name] if word == "USER"]
        assert users and users[-1].split(":")[0] not in ("root", "0")
    assert [rest for word, rest in stages["daemon"] if word == "ENTRYPOINT"] == ['["gcs"]']
    for word, rest in instructions:
        if word == "COPY":
            source = rest.split()[0]
            assert (ROOT / source).exists(), f"COPY of a missing path {source}"
    runs = " ".join(rest for word, rest in instructions if word == "RUN")
    assert "pip install" in runs and "--no-cache-dir" in runs


def test_the_daemon_image_holds_no_simulator_and_its_build_proves_it() -> None:
    stages = _stages()
    copied = {rest.split()[0] for name in ("base", "daemon") for word, rest in stages[name]
              if word == "COPY"}
    assert {"gcs", "wireformat", "vision", "guidance"} <= copied
    assert not copied & {"sitl", "flighttest", "examples"}
    check = " ".join(rest for word, rest in stages["daemon"] if word == "RUN")
    assert "! python -c \"import sitl\"" in check and "gcs run --help" in check
    sim = {rest.split()[0] for word, rest in stages["sim"] if word == "COPY"}
    assert {"sitl", "flighttest", "examples"} <= sim


def test_compose_runs_mosquitto_sitl_and_daemon_against_each_other() -> None:
    compose = yaml.safe_load(COMPOSE.read_text())
    services = compose["services"]
    assert set(services) == {"mosquitto", "sitl", "gcs"}
    assert services["mosquitto"]["image"].startswith("eclipse-mosquitto:")
    sitl = services["sitl"]
    gcs = services["gcs"]
    assert sitl["entrypoint"] == ["sitl"]
    assert sitl["build"]["target"] == "sim" and gcs["build"]["target"] == "daemon"
    scenario = sitl["command"][sitl["command"].index("--scenario") + 1]
    assert scenario.startswith("/opt/uav-gcs/")
    assert (ROOT / scenario.removeprefix("/opt/uav-gcs/")).is_file()
    mavlink = sitl["command"][sitl["command"].index("--mavlink") + 1]
    connect = gcs["command"][gcs["command"].index("--connect") + 1]
    assert mavlink == f"udpout:gcs:{connect.rsplit(':', 1)[1]}"
    mqtt = gcs["command"][gcs["command"].index("--mqtt") + 1]
    assert re.fullmatch(r"mqtts?://mosquitto:\d+", mqtt)
    assert set(gcs["depends_on"]) == {"mosquitto", "sitl"}
    joined = " ".join(map(str, gcs["command"] + sitl["command"]))
    assert "password" not in joined.lower()
    for volume in services["mosquitto"]["volumes"]:
        host = volume.split(":")[0]
        if "secrets" not in host:
            assert (ROOT / host).is_file(), f"compose mounts a missing file {host}"
    for secret in compose["secrets"].values():
        assert secret["file"].startswith("./docker/secrets/")


def test_broker_config_requires_passwords_and_acl_gives_operators_only_commands() -> None:
    conf = (ROOT / "docker" / "mosquitto.conf").read_text()
    assert "allow_anonymous false" in conf and "acl_file" in conf
    acl = (ROOT / "docker" / "mosquitto.acl").read_text()
    operator = acl.split("user operator", 1)[1].split("user ", 1)[0]
    assert "topic write uavgcs/vehicle/+/command" in operator
    assert "readwrite" not in operator
    viewer = acl.split("user viewer", 1)[1]
    assert "write" not in viewer


def test_secrets_and_keys_stay_out_of_the_build_context() -> None:
    ignored = (ROOT / ".dockerignore").read_text().split()
    assert "*.key" in ignored and ".venv" in ignored
    assert (ROOT / "docker" / "secrets" / ".gitignore").read_text().split()[0] == "*"


@pytest.mark.external
@pytest.mark.slow
@pytest.mark.timeout(900)
def test_image_builds_and_runs_the_daemon_help() -> None:
    reason = _docker_usable()
    if reason is not None:
        pytest.skip(f"docker image build needs a docker daemon: {reason}")
    tag = "uav-gcs-companion:test"
    subprocess.run(["docker", "build", "-t", tag, str(ROOT)], check=True, timeout=840)
    subprocess.run(["docker", "build", "--target", "sim", "-t", f"{tag}-sim", str(ROOT)],
                   check=True, timeout=840)
    no_sitl = subprocess.run(["docker", "run", "--rm", "--entrypoint", "python", tag, "-c",
                              "import sitl"], capture_output=True, text=True, timeout=60)
    assert no_sitl.returncode != 0 and "No module named 'sitl'" in no_sitl.stderr
    out = subprocess.run(["docker", "run", "--rm", tag, "--help"], capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0 and "run" in out.stdout
    who = subprocess.run(["docker", "run", "--rm", "--entrypoint", "id", tag, "-u"],
                         capture_output=True, text=True, timeout=60)
    assert who.stdout.strip() != "0"
