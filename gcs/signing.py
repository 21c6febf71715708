"""MAVLink 2 signing for the ground station: keys, the codec's verifier, and provisioning.

With a key configured the daemon signs everything it sends and refuses (and counts) every
vehicle packet that is unsigned, badly signed, replayed, or opens a stream more than a minute
in the past (`wireformat.signing` holds the verifier shared with the SITL and says what it
adds to pymavlink's). This module is the key management around it:

* `load_key_file` (shared with the SITL, from `wireformat.signing`) -- a key file holds
  64 hexadecimal characters (one line) or exactly 32 raw bytes;
* `key_from_passphrase` -- SHA-256 of a passphrase, the convention of MAVProxy's
  ``signing setup`` and Mission Planner, so a key typed there matches;
* `key_from_environment` -- ``GCS_SIGNING_KEY`` (64 hex characters), for containers;
* `codec_signing` -- the `gcs.codec.SigningConfig` of a key (the codec installs the strict
  verifier itself, `wireformat.signing.install_signing`);
* `apply_signing` -- the same verifier on any other pymavlink object (a MAVProxy-style tool);
* `setup_signing_message` -- the SETUP_SIGNING message that provisions the key to a vehicle
  (docs/signing.md);
* ``python -m gcs.signing keygen FILE`` -- a new random key in a 0600 file.

A key is never logged, printed, or included in a repr or an error message.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import secrets
import stat
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from gcs.codec import SigningConfig
from wireformat.signing import (
    KEY_BYTES,
    SigningCounters,
    accept_message_ids,
    install_signing,
    key_from_hex,
    load_key_file,
    signing_timestamp,
)

__all__ = ["ENV_SIGNING_KEY", "KEY_BYTES", "SigningCounters", "apply_signing", "codec_signing",
           "key_from_environment", "key_from_passphrase", "load_key_file", "main",
           "setup_signing_message", "write_key_file"]

ENV_SIGNING_KEY = "GCS_SIGNING_KEY"


def key_from_passphrase(passphrase: str) -> bytes:
    """SHA-256 of the UTF-8 passphrase, as MAVProxy's ``signing setup`` derives its key."""
    if not passphrase:
        raise ValueError("signing passphrase is empty")
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


def key_from_environment(environ: Mapping[str, str] | None = None) -> bytes | None:
    """The key in ``GCS_SIGNING_KEY`` (64 hex characters), None when unset or empty."""
    env = os.environ if environ is None else environ
    value = env.get(ENV_SIGNING_KEY, "")
    if not value.strip():
        return None
    return key_from_hex(value, f"environment variable {ENV_SIGNING_KEY}")


def write_key_file(path: str | Path, key: bytes) -> None:
    """Write `key` as one hex line to a new file readable by its owner only."""
    if len(key) != KEY_BYTES:
        raise ValueError("a MAVLink signing key must be exactly 32 bytes")
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, stat.S_IRUSR | stat.S_IWUSR)
    with os.fdopen(fd, "w") as handle:
        handle.write(key.hex() + "\n")


def codec_signing(key: bytes, link_id: int = 0, accept_unsigned: bool = False
                  ) -> SigningConfig:
    """The codec's signing config for `key` (signing everything sent with `link_id`)."""
    return SigningConfig(secret_key=key, link_id=link_id, sign_outgoing=True,
                         accept_unsigned=accept_unsigned)


def apply_signing(mav: Any, config: SigningConfig,
                  wall_clock: Callable[[], float] = time.time) -> SigningCounters:
    """Put `config` on pymavlink object `mav` with the strict verifier; its counters.

    With `config.accept_unsigned` unsigned packets pass (a vehicle being set up); badly
    signed and replayed ones never do.
    """
    policy = (lambda _msg_id: True) if config.accept_unsigned else accept_message_ids(())
    return install_signing(mav, config.secret_key, config.link_id,
                           sign_outgoing=config.sign_outgoing, accept_unsigned=policy,
                           wall_clock=wall_clock)


def setup_signing_message(mav: Any, target_system: int, target_component: int, key: bytes,
                          unix_s: float | None = None) -> Any:
    """SETUP_SIGNING giving vehicle `target_system` the key `key`, its initial timestamp the
    signing time of `unix_s` (default now). An all-zero key with timestamp 0 switches the
    vehicle's signing off; this function refuses to build that by accident."""
    if len(key) != KEY_BYTES:
        raise ValueError("a MAVLink signing key must be exactly 32 bytes")
    if not any(key):
        raise ValueError("an all-zero key would be read as 'disable signing'")
    stamp = signing_timestamp(time.time() if unix_s is None else unix_s)
    return mav.setup_signing_encode(target_system, target_component, list(key), stamp)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m gcs.signing keygen FILE``: a fresh random key, file mode 0600."""
    parser = argparse.ArgumentParser(prog="python -m gcs.signing",
                                     description="MAVLink 2 signing key tools")
    sub = parser.add_subparsers(dest="action", required=True)
    keygen = sub.add_parser("keygen", help="write a new random key to FILE (mode 0600)")
    keygen.add_argument("file", type=Path)
    args = parser.parse_args(argv)
    try:
        write_key_file(args.file, secrets.token_bytes(KEY_BYTES))
    except FileExistsError:
        print(f"error: {args.file} exists; refusing to overwrite a key", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"error: cannot write {args.file}: {exc.strerror}", file=sys.stderr)
        return 2
    print(f"wrote a new signing key to {args.file}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
