"""Where the web view listens and who may command through it: the ``web`` setting
(``HOST:PORT``) and the ``web_token`` secret, checked before anything starts.

A bind on a loopback address is reachable only from this machine, so viewing without a token
is safe there; anywhere else a token is required (`WebAddressError` at start otherwise).
Operator commands always need the token: with none configured, the page is view-only.
"""

from __future__ import annotations

import hmac
import ipaddress
from dataclasses import dataclass, field

MIN_TOKEN_CHARS = 16
"""Shortest token accepted: 16 characters of a random token leave no guessing by trial."""


class WebAddressError(ValueError):
    """A ``web`` setting that cannot be served (the message says why)."""


@dataclass(frozen=True)
class WebConfig:
    """host, port: where to listen (port 0: any free one); token: the operators' secret
    (None: view-only, allowed on loopback only)."""

    host: str
    port: int
    token: str | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if not 0 <= self.port <= 65535:
            raise WebAddressError(f"web: port must be 0..65535, got {self.port}")
        if not self.host:
            raise WebAddressError("web: empty host")
        if self.token is not None and len(self.token) < MIN_TOKEN_CHARS:
            raise WebAddressError(f"web_token: at least {MIN_TOKEN_CHARS} characters, "
                                  f"got {len(self.token)}")
        if self.token is None and not is_loopback(self.host):
            raise WebAddressError(
                f"web: refusing to serve on {self.host} without a token: anyone who can "
                f"reach it could command the aircraft; set web_token in the config file or "
                f"GCS_WEB_TOKEN, or bind to 127.0.0.1")

    def token_matches(self, offered: object) -> bool:
        """True when `offered` is the configured token (compared in constant time)."""
        if self.token is None or not isinstance(offered, str):
            return False
        return hmac.compare_digest(offered.encode("utf-8"), self.token.encode("utf-8"))


def is_loopback(host: str) -> bool:
    """True for ``localhost`` and the loopback addresses (127.0.0.0/8, ::1)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def parse_web_address(text: str, token: str | None = None) -> WebConfig:
    """`WebConfig` of ``HOST:PORT`` (``[::1]:8080`` for IPv6); WebAddressError naming the
    problem."""
    host, sep, port_text = text.strip().rpartition(":")
    if not sep or not host:
        raise WebAddressError(f"web: expected HOST:PORT, got {text!r}")
    try:
        port = int(port_text)
    except ValueError:
        raise WebAddressError(f"web: port {port_text!r} is not a number") from None
    if host.startswith("["):
        if not host.endswith("]"):
            raise WebAddressError(f"web: unbalanced brackets in {text!r}")
        host = host[1:-1]
    return WebConfig(host, port, token)
