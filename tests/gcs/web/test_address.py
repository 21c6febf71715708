"""The ``web`` setting and its token: loopback binds may be view-only, any other bind needs a
token, the token comes from the config file or GCS_WEB_TOKEN and never from a flag."""

from __future__ import annotations

import pytest

from gcs.config import ConfigError, build_config, config_as_dict, load_config
from gcs.web.address import WebAddressError, WebConfig, is_loopback, parse_web_address

TOKEN = "0123456789abcdef-token"


@pytest.mark.parametrize("host", ["127.0.0.1", "127.5.6.7", "localhost", "::1", "[::1]"])
def test_loopback_hosts_are_recognised(host: str) -> None:
    assert is_loopback(host)


@pytest.mark.parametrize("host", ["0.0.0.0", "192.168.1.20", "::", "gcs.example.org", ""])
def test_other_hosts_are_not_loopback(host: str) -> None:
    assert not is_loopback(host)


def test_address_parses_host_and_port() -> None:
    assert parse_web_address("127.0.0.1:8080") == WebConfig("127.0.0.1", 8080)
    assert parse_web_address("[::1]:0").host == "::1"
    assert parse_web_address("0.0.0.0:80", TOKEN).token == TOKEN


@pytest.mark.parametrize("text", ["8080", ":8080", "127.0.0.1:", "127.0.0.1:http",
                                  "127.0.0.1:70000", "[::1:8080"])
def test_malformed_addresses_are_refused_by_name(text: str) -> None:
    with pytest.raises(WebAddressError, match="web"):
        parse_web_address(text)


def test_non_loopback_without_a_token_is_refused() -> None:
    with pytest.raises(WebAddressError, match="without a token"):
        parse_web_address("0.0.0.0:8080")
    assert parse_web_address("0.0.0.0:8080", TOKEN).token == TOKEN


def test_a_short_token_is_refused() -> None:
    with pytest.raises(WebAddressError, match="at least 16"):
        parse_web_address("127.0.0.1:8080", "short")


def test_token_check_takes_only_the_exact_string() -> None:
    config = WebConfig("127.0.0.1", 0, TOKEN)
    assert config.token_matches(TOKEN)
    for wrong in (TOKEN + "x", TOKEN[:-1], "", None, 42, [TOKEN]):
        assert not config.token_matches(wrong)
    assert not WebConfig("127.0.0.1", 0).token_matches("")


def test_daemon_config_reads_web_from_file_and_environment() -> None:
    config = build_config({"web": "0.0.0.0:8080", "web_token": TOKEN})
    web = config.web_config()
    assert web is not None and web.host == "0.0.0.0" and web.token == TOKEN
    config = load_config(None, {"GCS_WEB": "127.0.0.1:9000", "GCS_WEB_TOKEN": TOKEN}, {})
    assert config.web_config() == WebConfig("127.0.0.1", 9000, TOKEN)
    # The token is a secret: never written back out, never in the repr; nor is the address
    # it guards (a non-loopback one would not load back without it).
    assert "web_token" not in config_as_dict(config) and TOKEN not in repr(config)
    exposed = build_config({"web": "0.0.0.0:8080", "web_token": TOKEN})
    assert build_config(config_as_dict(exposed)).web is None
    view_only = build_config({"web": "127.0.0.1:8080"})
    assert build_config(config_as_dict(view_only)).web == "127.0.0.1:8080"


def test_daemon_config_refuses_a_non_loopback_web_without_token() -> None:
    with pytest.raises(ConfigError, match="without a token"):
        load_config(None, {"GCS_WEB": "0.0.0.0:9000"}, {})
