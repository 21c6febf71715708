"""`gcs run` configuration: file, GCS_* variables and flags, unknown keys refused by name."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest

from gcs.config import (
    ConfigError,
    DaemonConfig,
    add_config_flags,
    build_config,
    config_as_dict,
    config_keys,
    env_name,
    env_overrides,
    flag_name,
    flag_overrides,
    load_config,
)

GOOD = """
connect = ["udpin:127.0.0.1:14550"]
tlog = "flight.tlog"
[vision]
hfov_deg = 70.0
[gcs]
behaviour = "step_response"
[[gcs.steps]]
roll_deg = 15.0
hold_s = 4.0
"""


def _flags(argv: list[str]) -> dict[str, object]:
    parser = argparse.ArgumentParser()
    add_config_flags(parser)
    return flag_overrides(parser.parse_args(argv))


def test_file_loads_into_the_schema(tmp_path: Path) -> None:
    path = tmp_path / "gcs.toml"
    path.write_text(GOOD)
    config = load_config(path, {}, {})
    assert config.vision.hfov_deg == 70.0
    assert config.gcs.steps[0].roll_deg == 15.0
    assert config.connect == ["udpin:127.0.0.1:14550"]


@pytest.mark.parametrize(("text", "needle"), [
    ("conect = ['udpin:127.0.0.1:1']", "conect: unknown key"),
    ("[vision]\nhfov_dg = 60", "vision.hfov_dg: unknown key"),
    ("[gcs]\nbehavior = 'none'", "gcs.behavior: unknown key"),
    ("target_system = 0", "target_system: must be >= 1"),
    ("connect = ['udpn:127.0.0.1:1']", "connect[0]"),
    ("[vision]\nhfov_deg = 'wide'", "vision.hfov_deg: expected a number"),
    ("tlog = ", "malformed TOML"),
])
def test_bad_config_files_are_refused_naming_the_key(tmp_path: Path, text: str,
                                                     needle: str) -> None:
    path = tmp_path / "gcs.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_config(path, {}, {})
    assert needle in str(info.value)


def test_every_key_has_an_environment_variable_and_a_flag() -> None:
    keys = config_keys()
    assert {"connect", "tlog", "vision.hfov_deg", "gcs.behaviour", "gcs.steps"} <= set(keys)
    flags = _flags([flag_name(k) + "=1" for k in ("vision.min_area_px",)])
    assert flags == {"vision.min_area_px": 1}
    assert env_name("vision.hfov_deg") == "GCS_VISION_HFOV_DEG"


def test_flags_beat_environment_which_beats_the_file(tmp_path: Path) -> None:
    path = tmp_path / "gcs.toml"
    path.write_text(GOOD)
    env = {"GCS_VISION_HFOV_DEG": "80", "GCS_TLOG": "env.tlog", "HOME": "/root"}
    config = load_config(path, env, _flags(["--tlog", "flag.tlog"]))
    assert config.vision.hfov_deg == 80.0
    assert config.tlog == "flag.tlog"


def test_values_are_toml_or_plain_text() -> None:
    flags = _flags(["--connect", "udpin:127.0.0.1:5000", "--connect", "udpin:127.0.0.1:5001",
                    "--gcs-steps", "[{hold_s = 2, roll_deg = 10}]", "--log-format", "json"])
    config = build_config({}, [flags])
    assert config.connect == ["udpin:127.0.0.1:5000", "udpin:127.0.0.1:5001"]
    assert config.gcs.steps[0].hold_s == 2.0 and config.log_format == "json"
    assert build_config({}, [env_overrides({"GCS_CONNECT": "udpin:a:1,udpin:b:2"})]).connect == [
        "udpin:a:1", "udpin:b:2"]


def test_unknown_environment_variable_is_refused_by_name() -> None:
    with pytest.raises(ConfigError, match=r"GCS_VISON_HFOV_DEG.*did you mean GCS_VISION_HFOV_DEG"):
        env_overrides({"GCS_VISON_HFOV_DEG": "60"})


def test_bad_flag_value_is_refused_naming_the_key() -> None:
    with pytest.raises(ConfigError, match=r"vision\.hfov_deg: expected a number"):
        build_config({}, [_flags(["--vision-hfov-deg", "wide"])])


def test_config_round_trips_through_json(tmp_path: Path) -> None:
    config = build_config({"gcs": {"behaviour": "step_response",
                                   "steps": [{"hold_s": 1.5, "pitch_deg": 3.0}]}})
    path = tmp_path / "c.json"
    path.write_text(json.dumps(config_as_dict(config)))
    assert load_config(path, {}, {}) == config
    assert DaemonConfig().pipeline_config().setpoint_rate_hz >= 10.0
