"""Mosquitto broker configuration for the ground link: password file, ACL, listener, process.

The password file uses mosquitto 2's PBKDF2-SHA512 format
(``user:$7$<iterations>$<base64 salt>$<base64 hash>``, what ``mosquitto_passwd`` writes), so
no broker tool is needed to make credentials. The ACL is the security rule of the link: only
the operator account may publish commands, only the vehicle account may publish telemetry,
events, acks and status. ``start_broker`` runs a broker for tests and benches (loopback only).
"""

from __future__ import annotations

import base64
import hashlib
import os
import secrets
import shutil
import socket
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

PBKDF2_ITERATIONS = 101  # mosquitto_passwd's default for $7$
SALT_BYTES = 12


def hash_password(password: str, *, salt: bytes | None = None,
                  iterations: int = PBKDF2_ITERATIONS) -> str:
    """The ``$7$...`` hash mosquitto 2 accepts in a password file."""
    salt = secrets.token_bytes(SALT_BYTES) if salt is None else salt
    digest = hashlib.pbkdf2_hmac("sha512", password.encode(), salt, iterations)
    return (f"$7${iterations}${base64.b64encode(salt).decode()}"
            f"${base64.b64encode(digest).decode()}")


def check_password(password: str, hashed: str) -> bool:
    """True when ``password`` matches a ``$7$`` hash (as the broker would decide)."""
    parts = hashed.split("$")
    if len(parts) != 5 or parts[1] != "7":
        raise ValueError(f"not a mosquitto $7$ hash: {hashed[:12]!r}...")
    iterations, salt = int(parts[2]), base64.b64decode(parts[3])
    return secrets.compare_digest(hash_password(password, salt=salt, iterations=iterations),
                                  hashed)


def new_password() -> str:
    return secrets.token_urlsafe(18)


@dataclass(frozen=True)
class Accounts:
    """The two accounts of the ground link and their clear-text passwords."""

    operator_user: str
    operator_password: str
    vehicle_user: str
    vehicle_password: str

    @classmethod
    def fresh(cls, operator_user: str = "operator", vehicle_user: str = "vehicle") -> Accounts:
        return cls(operator_user, new_password(), vehicle_user, new_password())


def password_file_text(accounts: Accounts) -> str:
    return (f"{accounts.operator_user}:{hash_password(accounts.operator_password)}\n"
            f"{accounts.vehicle_user}:{hash_password(accounts.vehicle_password)}\n")


def acl_text(accounts: Accounts, topic_prefix: str = "aaal", vehicle_id: str = "+") -> str:
    """Mosquitto ACL: deny by default (users not listed, and topics not listed, get nothing)."""
    base = f"{topic_prefix}/{vehicle_id}"
    return "\n".join([
        "# aaal ground link ACL: only the operator commands; only the vehicle reports.",
        f"user {accounts.operator_user}",
        f"topic write {base}/cmd",
        f"topic read {base}/telemetry",
        f"topic read {base}/event",
        f"topic read {base}/ack",
        f"topic read {base}/status",
        f"topic read {base}/mocap",
        "",
        f"user {accounts.vehicle_user}",
        f"topic read {base}/cmd",
        f"topic write {base}/telemetry",
        f"topic write {base}/event",
        f"topic write {base}/ack",
        f"topic readwrite {base}/status",
        f"topic write {base}/mocap",
        "",
    ])


@dataclass(frozen=True)
class TlsFiles:
    cafile: str
    certfile: str
    keyfile: str
    port: int = 8883


LOOPBACK = "127.0.0.1"


def broker_conf_text(*, port: int, password_file: str, acl_file: str,
                     bind_address: str = "127.0.0.1", tls: TlsFiles | None = None,
                     run_as_user: str | None = None, log_dest: str = "stderr",
                     username_as_clientid: bool = False) -> str:
    """A complete mosquitto.conf; paths should be absolute (mosquitto resolves them from its
    working directory, not from the config file).

    With ``tls`` the TLS listener is on ``bind_address`` and the plaintext one only on
    loopback: a password must never cross the arena network in clear. ``bind_address`` is never
    all interfaces (``0.0.0.0``, ``::``): name the arena interface's address.

    ``username_as_clientid`` makes the broker replace every client id by the login's name
    (mosquitto's ``use_username_as_clientid``), so no login can take another's id and kick it
    off (MQTT's session takeover); each concurrent process then needs its own login."""
    if bind_address in ("0.0.0.0", "::", ""):
        raise ValueError(f"bind_address {bind_address!r}: listen on the arena interface's "
                         "address, not on all interfaces")
    lines = [
        "# aaal ground-link broker (written by scripts/make_broker_config.py)",
        "per_listener_settings false",
        "allow_anonymous false",
        f"password_file {password_file}",
        f"acl_file {acl_file}",
        "persistence false",
        f"log_dest {log_dest}",
        "log_type error",
        "log_type warning",
        "log_type notice",
        "log_type information",
        "connection_messages true",
    ]
    if run_as_user:
        lines.append(f"user {run_as_user}")
    # A listener option written before the first ``listener`` line would open mosquitto's
    # default listener (port 1883, all interfaces): each goes after its listener.
    per_listener = ["use_username_as_clientid true"] if username_as_clientid else []
    lines += [f"listener {port} {LOOPBACK if tls is not None else bind_address}", *per_listener]
    if tls is not None:
        lines += [f"listener {tls.port} {bind_address}", f"cafile {tls.cafile}",
                  f"certfile {tls.certfile}", f"keyfile {tls.keyfile}",
                  "tls_version tlsv1.2", *per_listener]
    return "\n".join(lines) + "\n"


@dataclass(frozen=True)
class BrokerFiles:
    conf: Path
    password_file: Path
    acl_file: Path


def write_broker_config(out_dir: str | Path, accounts: Accounts, *, port: int = 1883,
                        bind_address: str = "127.0.0.1", topic_prefix: str = "aaal",
                        vehicle_id: str = "+", tls: TlsFiles | None = None,
                        run_as_user: str | None = None,
                        username_as_clientid: bool = False) -> BrokerFiles:
    """Write ``mosquitto.conf``, ``passwd`` and ``acl`` into ``out_dir`` (passwd mode 0600)."""
    out = Path(out_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    files = BrokerFiles(out / "mosquitto.conf", out / "passwd", out / "acl")
    files.password_file.write_text(password_file_text(accounts))
    os.chmod(files.password_file, 0o600)
    files.acl_file.write_text(acl_text(accounts, topic_prefix, vehicle_id))
    files.conf.write_text(broker_conf_text(port=port, password_file=str(files.password_file),
                                           acl_file=str(files.acl_file),
                                           bind_address=bind_address, tls=tls,
                                           run_as_user=run_as_user,
                                           username_as_clientid=username_as_clientid))
    return files


def local_broker_user() -> str | None:
    """``root`` when we are root: a local test broker then keeps the rights to read its files in
    a private temporary directory instead of dropping to the ``mosquitto`` user."""
    return "root" if hasattr(os, "geteuid") and os.geteuid() == 0 else None


def find_mosquitto() -> str | None:
    """The broker executable (Debian puts it in /usr/sbin, often not on PATH)."""
    found = shutil.which("mosquitto")
    if found:
        return found
    return "/usr/sbin/mosquitto" if os.access("/usr/sbin/mosquitto", os.X_OK) else None


def wait_port(host: str, port: int, timeout_s: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with socket.socket() as s:
            s.settimeout(0.2)
            if s.connect_ex((host, port)) == 0:
                return True
        time.sleep(0.02)
    return False


def start_broker(conf: str | Path, *, host: str = "127.0.0.1", port: int,
                 log_path: str | Path | None = None) -> subprocess.Popen[bytes]:
    """Start mosquitto on ``conf`` and wait until it listens on ``host:port``.

    Raises RuntimeError (with the broker's output) when it does not come up.
    """
    exe = find_mosquitto()
    if exe is None:
        raise RuntimeError("mosquitto not found: apt-get install -y mosquitto")
    log_file = open(log_path, "ab") if log_path else subprocess.DEVNULL  # noqa: SIM115
    try:
        proc = subprocess.Popen([exe, "-c", str(conf)], stdout=log_file, stderr=log_file)
    finally:
        if log_path:
            log_file.close()  # the child holds its own copy
    if not wait_port(host, port):
        proc.kill()
        proc.wait()
        detail = Path(log_path).read_text()[-2000:] if log_path else ""
        raise RuntimeError(f"mosquitto did not listen on {host}:{port}: {detail}")
    return proc


def stop_broker(proc: subprocess.Popen[bytes], *, kill: bool = False) -> None:
    """Stop a broker from :func:`start_broker`; ``kill`` sends SIGKILL (a crash, no goodbye)."""
    if proc.poll() is None:
        proc.kill() if kill else proc.terminate()
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
