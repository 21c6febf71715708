"""The configuration of `gcs run`: a TOML file, environment variables GCS_*, and flags.

One schema, `DaemonConfig`, filled by the generic dataclass mapper the scenario file uses
too (`wireformat.dataclass_loader.load_dataclass`: types from the type hints, dataclass
defaults, ranges from field metadata, unknown keys refused by name with the known ones
listed). Its ``[gcs]`` table is `gcs.config_schema.GcsConfig`, the same as a scenario's
``[gcs]`` section (`flighttest.scenario`), so both say the same thing the same way.

Every key is also settable, in increasing precedence, by

* an environment variable: ``GCS_`` + the key path in upper case with dots as ``_``
  (``GCS_CONNECT``, ``GCS_VISION_HFOV_DEG``, ``GCS_GCS_BEHAVIOUR``);
* a flag: ``--`` + the key path with dots and underscores as ``-`` (``--connect``,
  ``--vision-hfov-deg``, ``--gcs-behaviour``); `add_config_flags` adds them to a parser.

Values from the environment and flags are read as TOML values (``60``, ``true``,
``[{hold_s = 5, roll_deg = 20}]``); text that is not TOML is taken as a string, so
``--connect udpin:127.0.0.1:14550`` needs no quotes. A list of strings (connect) or of
integers (system_ids) may also be given comma-separated, and a single integer stands for a list
of one. An unknown GCS_* variable is refused by name like an unknown key.
"""

from __future__ import annotations

import argparse
import dataclasses
import difflib
import tomllib
import types
import typing
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from gcs.config_schema import GcsConfig
from gcs.mqtt import MqttConfig
from gcs.pipeline import PipelineConfig, VisionConfig
from gcs.safety_floor import SafetyConfig
from gcs.web.address import WebConfig, parse_web_address
from wireformat.dataclass_loader import LoadError, between, load_dataclass
from wireformat.signing import key_from_hex, load_key_file

ENV_PREFIX = "GCS_"

SECRET_KEYS = frozenset({"mqtt_username", "mqtt_password", "signing_key", "web_token"})
"""Keys settable from the file and the environment only: no flag (a command line is visible to
every user of the machine), and never written back out by `config_as_dict`."""


class ConfigError(ValueError):
    """A configuration that cannot be used; the message names the key, variable or flag."""


@dataclass(frozen=True)
class DaemonConfig:
    """The whole `gcs run` configuration (docs/gcs-daemon.md lists every key).

    connect: link URLs (gcs.transport); the first carries the vehicle's commands.
    tlog: record every packet sent and received there.
    target_system: the vehicle's MAVLink system id (when `system_ids` is not given).
    system_ids: the vehicles to serve, by MAVLink system id, each with its own pipeline and
        behaviour (gcs.daemon); None (the default) serves `target_system` alone; ``"any"``
        (held as the empty list) serves every vehicle the links accept, in the order heard.
    exit_after_link_lost_s: stop the daemon when the vehicle has been silent this long
        (0 = keep waiting, as a field daemon should).
    peer_address: ``HOST:PORT`` the vehicles of the UDP links speak from (frames from anywhere
        else refused); None: each system id locks onto the address of its first HEARTBEAT.
    follow_sender: answer each vehicle wherever it last spoke from (opt-in: on an unsigned
        link anyone who reaches the port then takes the replies; docs/gcs-link.md).
    safety: the floor kept under every behaviour and the take-command gate (gcs.safety_floor).
    video: cameras taken from video streams instead of MAVLink, each ``CAMERA=URL``
        (gcs.stream_camera); video_latency_s: the streams' calibrated latency (glass to
        decoder of the fastest frame), subtracted from their capture times.
    """

    connect: list[str] = field(default_factory=lambda: ["udpin:127.0.0.1:14550"])
    tlog: str | None = None
    target_system: int = field(default=1, metadata=between(1, 255))
    system_ids: list[int] | None = None
    log_format: Literal["kv", "json"] = "kv"
    max_frame_age_s: float = field(default=1.0, metadata=between(0.0, 60.0, open_low=True))
    mode_retry_s: float = field(default=2.0, metadata=between(0.0, 60.0, open_low=True))
    link_timeout_s: float = field(default=3.0, metadata=between(0.0, 600.0, open_low=True))
    exit_after_link_lost_s: float = field(default=0.0, metadata=between(0.0, None))
    mqtt: str | None = None
    mqtt_username: str | None = None
    mqtt_password: str | None = field(default=None, repr=False)
    mqtt_password_file: str | None = None
    mqtt_prefix: str = "uavgcs"
    mqtt_gcs_id: str = "gcs"
    mqtt_tls_ca_file: str | None = None
    mqtt_tls_cert_file: str | None = None
    mqtt_tls_key_file: str | None = None
    mqtt_tls_insecure: bool = False
    signing_key_file: str | None = None
    signing_key: str | None = field(default=None, repr=False)
    signing_link_id: int = field(default=0, metadata=between(0, 255))
    peer_address: str | None = None
    follow_sender: bool = False
    web: str | None = None
    web_token: str | None = field(default=None, repr=False)
    video: list[str] = field(default_factory=list)
    video_latency_s: float = field(default=0.0, metadata=between(0.0, 10.0))
    vision: VisionConfig = field(default_factory=VisionConfig)
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    gcs: GcsConfig = field(default_factory=GcsConfig)

    def __post_init__(self) -> None:
        if not self.connect:
            raise ValueError("connect: at least one link URL is needed")
        from gcs.transport import parse_transport_url

        for i, url in enumerate(self.connect):
            try:
                parse_transport_url(url)
            except ValueError as exc:
                raise ValueError(f"connect[{i}]: {exc}") from None
        from gcs.stream_camera import parse_video_source

        for i, source in enumerate(self.video):
            try:
                parse_video_source(source)
            except ValueError as exc:
                raise ValueError(f"video[{i}]: {exc}") from None
        if self.system_ids is not None:
            bad = [s for s in self.system_ids if not 1 <= s <= 255]
            if bad:
                raise ValueError(f"system_ids: each must be 1..255, got {bad}")
            repeated = sorted({s for s in self.system_ids if self.system_ids.count(s) > 1})
            if repeated:
                raise ValueError(f"system_ids: {repeated} given more than once")
        if self.peer_address is not None:
            from gcs.link_types import parse_peer_address

            parse_peer_address(self.peer_address)
            if self.follow_sender:
                raise ValueError("peer_address and follow_sender: give one, not both")
        if self.signing_key is not None and self.signing_key_file is not None:
            raise ValueError("signing_key and signing_key_file: give one, not both")
        if self.mqtt is not None:
            self.mqtt_config()
        self.signing_secret()
        self.web_config()

    def web_config(self) -> WebConfig | None:
        """The web view's address and token (docs/web.md); None without ``web``."""
        return None if self.web is None else parse_web_address(self.web, self.web_token)

    def mqtt_config(self) -> MqttConfig | None:
        """The MQTT bridge's settings (docs/mqtt.md); None without ``mqtt``."""
        if self.mqtt is None:
            return None
        password = self.mqtt_password
        if password is None and self.mqtt_password_file is not None:
            try:
                password = Path(self.mqtt_password_file).read_text(encoding="utf-8").strip()
            except (OSError, UnicodeDecodeError) as exc:
                raise ValueError(f"mqtt_password_file {self.mqtt_password_file}: cannot "
                                 f"read it: {exc}") from None
        try:
            return MqttConfig(self.mqtt, username=self.mqtt_username, password=password,
                              tls_ca_file=self.mqtt_tls_ca_file,
                              tls_cert_file=self.mqtt_tls_cert_file,
                              tls_key_file=self.mqtt_tls_key_file,
                              tls_insecure=self.mqtt_tls_insecure, prefix=self.mqtt_prefix,
                              gcs_id=self.mqtt_gcs_id)
        except ValueError as exc:
            raise ValueError(f"mqtt: {exc}") from None

    def signing_secret(self) -> bytes | None:
        """The MAVLink signing key (docs/signing.md); None: no signing."""
        if self.signing_key is not None:
            return key_from_hex(self.signing_key, "signing_key")
        if self.signing_key_file is not None:
            try:
                return load_key_file(self.signing_key_file)
            except OSError as exc:
                raise ValueError(f"signing_key_file {self.signing_key_file}: "
                                 f"{exc.strerror or exc}") from None
        return None

    def vehicle_ids(self) -> tuple[int, ...] | None:
        """The system ids served, in order (the first is the primary vehicle); None: any."""
        if self.system_ids is None:
            return (self.target_system,)
        return tuple(self.system_ids) if self.system_ids else None

    def pipeline_config(self, system_id: int | None = None) -> PipelineConfig:
        """The pipeline of vehicle `system_id` (default: the primary vehicle)."""
        if system_id is None:
            ids = self.vehicle_ids()
            system_id = ids[0] if ids else self.target_system
        return PipelineConfig(target_system=system_id,
                              setpoint_rate_hz=self.gcs.setpoint_rate_hz,
                              max_frame_age_s=self.max_frame_age_s,
                              mode_retry_s=self.mode_retry_s, vision=self.vision,
                              safety=self.safety)


def config_keys(cls: type = DaemonConfig, prefix: str = "") -> dict[str, Any]:
    """Every settable key path -> its type hint (sections flattened with dots)."""
    keys: dict[str, Any] = {}
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        hint = hints[f.name]
        path = f"{prefix}{f.name}"
        if dataclasses.is_dataclass(hint) and isinstance(hint, type):
            keys.update(config_keys(hint, f"{path}."))
        else:
            keys[path] = hint
    return keys


def env_name(key: str) -> str:
    return ENV_PREFIX + key.replace(".", "_").upper()


def flag_name(key: str) -> str:
    return "--" + key.replace(".", "-").replace("_", "-")


def _dest(key: str) -> str:
    return "cfg__" + key.replace(".", "__")


def parse_value(text: str, hint: Any) -> Any:
    """A flag or environment value: TOML if it parses, else the text (a comma list for
    list[str] and list[int]; one integer for list[int] is a list of one)."""
    try:
        value = tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        value = text
    inner = hint
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        options = [a for a in typing.get_args(hint) if a is not type(None)]
        inner = options[0] if len(options) == 1 else hint
    if typing.get_origin(inner) is list:
        args = typing.get_args(inner)
        if args and args[0] is str and isinstance(value, str):
            return [v.strip() for v in value.split(",") if v.strip()]
        if args and args[0] is int:
            if isinstance(value, int) and not isinstance(value, bool):
                return [value]
            if isinstance(value, str) and "," in value:
                parts = [v.strip() for v in value.split(",") if v.strip()]
                if all(p.isdigit() for p in parts):
                    return [int(p) for p in parts]
    if hint is str and not isinstance(value, str):
        return text
    return value


def _set_path(data: dict[str, Any], key: str, value: Any, source: str) -> None:
    node = data
    parts = key.split(".")
    for part in parts[:-1]:
        child = node.setdefault(part, {})
        if not isinstance(child, dict):
            raise ConfigError(f"{source}: {part} is not a table in the config file")
        node = child
    node[parts[-1]] = value


def env_overrides(environ: Mapping[str, str]) -> dict[str, Any]:
    """key -> value from GCS_* variables; ConfigError naming an unknown variable."""
    keys = config_keys()
    by_env = {env_name(k): k for k in keys}
    out: dict[str, Any] = {}
    for name, text in environ.items():
        if not name.startswith(ENV_PREFIX):
            continue
        key = by_env.get(name)
        if key is None:
            close = difflib.get_close_matches(name, list(by_env), n=1)
            hint = f" (did you mean {close[0]}?)" if close else ""
            raise ConfigError(f"environment variable {name}: unknown setting{hint}; known: "
                              f"{', '.join(sorted(by_env))}")
        out[key] = parse_value(text, keys[key])
    return out


def add_config_flags(parser: argparse.ArgumentParser) -> None:
    """One flag per config key (`flag_name`), default None (= not given)."""
    group = parser.add_argument_group("configuration (each key of the config file)")
    for key in config_keys():
        if key in SECRET_KEYS:
            continue
        if key == "connect":
            group.add_argument("--connect", action="append", dest=_dest(key), metavar="URL",
                               help="link URL (repeatable), e.g. udpin:127.0.0.1:14550")
        elif key == "video":
            group.add_argument("--video", action="append", dest=_dest(key),
                               metavar="CAMERA=URL",
                               help="camera from a video stream (repeatable), e.g. "
                                    "front=rtp://0.0.0.0:5600")
        else:
            group.add_argument(flag_name(key), dest=_dest(key), default=None, metavar="VALUE",
                               help=f"{key} ({env_name(key)})")


def flag_overrides(args: argparse.Namespace) -> dict[str, Any]:
    keys = config_keys()
    out: dict[str, Any] = {}
    for key, hint in keys.items():
        value = getattr(args, _dest(key), None)
        if value is None:
            continue
        if key == "connect":
            urls: list[str] = []
            for item in value:
                urls.extend(parse_value(item, hint))
            out[key] = urls
        elif key == "video":
            # Taken as given: a stream URL may hold commas, which a list would split at.
            out[key] = list(value)
        else:
            out[key] = parse_value(value, hint)
    return out


def read_config_file(path: str | Path) -> dict[str, Any]:
    """The TOML (or JSON, as `gcs fly` writes it) table of a config file; ConfigError."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{p}: config file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{p}: cannot read config file: {exc}") from None
    if p.suffix == ".json":
        import json

        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ConfigError(f"{p}: malformed JSON: {exc}") from None
        if not isinstance(data, dict):
            raise ConfigError(f"{p}: expected a JSON object")
        return data
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: malformed TOML: {exc}") from None


def build_config(file_data: Mapping[str, Any] | None = None,
                 overrides: Sequence[Mapping[str, Any]] = (),
                 source: str = "config") -> DaemonConfig:
    """DaemonConfig from a file's table plus override layers (key path -> value)."""
    data: dict[str, Any] = _deep_copy(dict(file_data or {}))
    for layer in overrides:
        for key, value in layer.items():
            _set_path(data, key, value, key)
    ids = data.get("system_ids")
    if isinstance(ids, str):
        if ids.strip().lower() != "any":
            raise ConfigError(f"{source}: system_ids: expected an array of system ids "
                              f"(1..255) or \"any\", got {ids!r}")
        data["system_ids"] = []
    try:
        return load_dataclass(DaemonConfig, data)
    except LoadError as exc:
        raise ConfigError(f"{source}: {exc}") from None


def load_config(path: str | Path | None, environ: Mapping[str, str],
                flags: Mapping[str, Any]) -> DaemonConfig:
    """File, then GCS_* variables, then flags."""
    data = read_config_file(path) if path is not None else {}
    return build_config(data, [env_overrides(environ), flags],
                        source=str(path) if path is not None else "config")


def config_as_dict(config: DaemonConfig) -> dict[str, Any]:
    """A plain table that `build_config` turns back into the same DaemonConfig (without its
    secrets, and without a ``web`` that needs the token left out)."""
    data = dataclasses.asdict(config)
    if config.system_ids == []:
        data["system_ids"] = "any"
    if config.web_token is not None:
        data["web"] = None
    return {k: v for k, v in data.items() if v is not None and k not in SECRET_KEYS}


def _deep_copy(data: dict[str, Any]) -> dict[str, Any]:
    return {k: _deep_copy(v) if isinstance(v, dict) else v for k, v in data.items()}
