"""A real Mosquitto broker for the tests, on a free loopback port with a generated config.

`MosquittoBroker` writes ``mosquitto.conf`` (plus a password file made with
``mosquitto_passwd`` and an ACL file when users are given, plus a self-signed certificate for
a TLS listener when asked) into a temporary directory, starts ``/usr/sbin/mosquitto -c`` on
it, and waits until the port accepts connections. `stop` kills it (SIGKILL: a crash, not a
clean shutdown) and `start` brings it back on the same port, which is how the tests restart
the broker under a running daemon. Nothing relies on a system service.
"""

from __future__ import annotations

import contextlib
import getpass
import os
import shutil
import signal
import socket
import subprocess
import time
from collections.abc import Mapping
from pathlib import Path

MOSQUITTO = shutil.which("mosquitto") or "/usr/sbin/mosquitto"
MOSQUITTO_PASSWD = shutil.which("mosquitto_passwd") or "/usr/bin/mosquitto_passwd"


def mosquitto_available() -> bool:
    return os.access(MOSQUITTO, os.X_OK) and os.access(MOSQUITTO_PASSWD, os.X_OK)


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def make_self_signed_certificate(directory: Path) -> tuple[Path, Path]:
    """(certificate, key) of a throw-away P-256 certificate for 127.0.0.1 (its own CA)."""
    cert = directory / "broker.crt"
    key = directory / "broker.key"
    subprocess.run(
        ["openssl", "req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1",
         "-nodes", "-keyout", str(key), "-out", str(cert), "-days", "1",
         "-subj", "/CN=127.0.0.1", "-addext", "subjectAltName=IP:127.0.0.1"],
        check=True, capture_output=True, timeout=30)
    return cert, key


class MosquittoBroker:
    """One broker process; `users` (name -> password) turns on authentication, `acl` is the
    text of an acl_file, `tls` adds a TLS listener on `tls_port`."""

    def __init__(self, directory: Path, users: Mapping[str, str] | None = None,
                 acl: str | None = None, tls: bool = False) -> None:
        self.directory = directory
        self.port = free_port()
        self.tls_port = free_port() if tls else 0
        self.certificate: Path | None = None
        self._process: subprocess.Popen[bytes] | None = None
        self.log_path = directory / "mosquitto.log"
        lines = [
            "persistence false",
            f"log_dest file {self.log_path}",
            "log_type error",
            "log_type warning",
            "log_type notice",
            "log_type information",
            "connection_messages true",
            f"listener {self.port} 127.0.0.1",
        ]
        if getpass.getuser() == "root":
            # Run as root, mosquitto drops to user "mosquitto", who cannot read the files
            # this test owns.
            lines.insert(0, "user root")
        if tls:
            cert, key = make_self_signed_certificate(directory)
            self.certificate = cert
            lines += [f"listener {self.tls_port} 127.0.0.1", f"certfile {cert}",
                      f"keyfile {key}"]
        if users:
            password_file = directory / "passwords"
            for index, (name, password) in enumerate(users.items()):
                args = [MOSQUITTO_PASSWD, "-b"] + (["-c"] if index == 0 else [])
                subprocess.run([*args, str(password_file), name, password], check=True,
                               capture_output=True, timeout=30)
            lines += ["per_listener_settings false", "allow_anonymous false",
                      f"password_file {password_file}"]
        else:
            lines.append("allow_anonymous true")
        if acl is not None:
            acl_file = directory / "acl"
            acl_file.write_text(acl)
            lines.append(f"acl_file {acl_file}")
        self.config_path = directory / "mosquitto.conf"
        self.config_path.write_text("\n".join(lines) + "\n")

    @property
    def url(self) -> str:
        return f"mqtt://127.0.0.1:{self.port}"

    @property
    def tls_url(self) -> str:
        return f"mqtts://127.0.0.1:{self.tls_port}"

    @property
    def running(self) -> bool:
        return self._process is not None and self._process.poll() is None

    def start(self, timeout_s: float = 10.0) -> None:
        if self.running:
            return
        self._process = subprocess.Popen([MOSQUITTO, "-c", str(self.config_path)],
                                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self._process.poll() is not None:
                err = self._process.stderr.read().decode() if self._process.stderr else ""
                raise RuntimeError(f"mosquitto exited with {self._process.returncode}: {err}"
                                   f"\n{self.log()}")
            with contextlib.suppress(OSError), \
                    socket.create_connection(("127.0.0.1", self.port), timeout=0.2):
                return
            time.sleep(0.02)
        raise RuntimeError(f"mosquitto did not listen on {self.port}:\n{self.log()}")

    def stop(self) -> None:
        """Kill the broker (SIGKILL, as a crash would)."""
        if self._process is None:
            return
        with contextlib.suppress(ProcessLookupError):
            self._process.kill()
        self._process.wait(timeout=10)
        if self._process.stderr is not None:
            self._process.stderr.close()
        self._process = None

    def pause(self) -> None:
        """Freeze the broker (SIGSTOP): connections stay open, nothing is answered -- a
        broker that has become very slow."""
        if self._process is not None:
            self._process.send_signal(signal.SIGSTOP)

    def resume(self) -> None:
        if self._process is not None:
            self._process.send_signal(signal.SIGCONT)

    def log(self) -> str:
        return self.log_path.read_text() if self.log_path.exists() else ""

    def __enter__(self) -> MosquittoBroker:
        self.start()
        return self

    def __exit__(self, *_: object) -> None:
        self.stop()
