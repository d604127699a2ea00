"""Configuration of the ground link (the ``[ground]`` table of the flight app's config).

Passwords are never in the TOML: the config names a file that holds the password (one line)
or an environment variable, so a config file can be shared without leaking a credential.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

from mocap.base.tomlconf import ConfigError, bounds, positive


@dataclass(frozen=True)
class TlsConfig:
    """Optional TLS towards the broker; off when ``enabled`` is false."""

    enabled: bool = False
    ca_file: str = ""  # empty: the system's trust store
    cert_file: str = ""  # client certificate, only if the broker asks for one
    key_file: str = ""
    insecure_skip_hostname_check: bool = False


@dataclass(frozen=True)
class GroundLinkConfig:
    """Where the broker is, who we are on it, and how hard the link may work.

    Topics are ``<topic_prefix>/<vehicle_id>/{telemetry,event,cmd,ack,status}`` (see
    docs/ground-link.md); the broker's ACL lets only the operator account publish on ``cmd``.
    """

    enabled: bool = True
    host: str = "127.0.0.1"
    port: int = field(default=1883, metadata=bounds(1, 65535))
    vehicle_id: str = "follower1"
    topic_prefix: str = "aaal"
    username: str = "vehicle"
    password_file: str = ""  # file holding the password on its first line
    password_env: str = "AAAL_MQTT_PASSWORD"  # used when password_file is empty
    telemetry_rate_hz: float = field(default=10.0, metadata=bounds(0.1, 100.0))
    # Bounded queues: telemetry keeps only the newest samples (drop-oldest); events and acks
    # keep the newest too, but are sent first and with QoS 1.
    telemetry_queue_len: int = field(default=4, metadata=bounds(1, 1000))
    event_queue_len: int = field(default=256, metadata=bounds(1, 100000))
    command_queue_len: int = field(default=16, metadata=bounds(1, 1000))
    keepalive_s: int = field(default=5, metadata=bounds(1, 600))
    publish_timeout_s: float = field(default=2.0, metadata=positive())
    reconnect_min_s: float = field(default=0.2, metadata=positive())
    reconnect_max_s: float = field(default=5.0, metadata=positive())
    kill_confirm_timeout_s: float = field(default=10.0, metadata=positive())
    max_command_bytes: int = field(default=1024, metadata=bounds(16, 65536))
    # the largest step of a console session's sequence number (one command with seq = 2**53
    # must not lock the session out)
    max_seq_jump: int = field(default=1000, metadata=bounds(1, 10**9))
    tls: TlsConfig = field(default_factory=TlsConfig)

    def __post_init__(self) -> None:
        if self.reconnect_max_s < self.reconnect_min_s:
            raise ValueError(f"reconnect_max_s={self.reconnect_max_s} is below "
                             f"reconnect_min_s={self.reconnect_min_s}")
        for name in ("vehicle_id", "topic_prefix"):
            value = getattr(self, name)
            if not value or any(c in value for c in "/+#\0 "):
                raise ValueError(f"{name}={value!r} must be a non-empty MQTT topic level "
                                 "without '/', '+', '#' or spaces")

    def topic(self, leaf: str) -> str:
        """The full topic of one of ``telemetry``, ``event``, ``cmd``, ``ack``, ``status``,
        ``mocap`` (bridge status, :mod:`aaal_flight.ground.mocap_uplink`)."""
        return f"{self.topic_prefix}/{self.vehicle_id}/{leaf}"

    def password(self) -> str | None:
        """Read the password from ``password_file`` or ``password_env``; None if neither is set.

        Raises :class:`ConfigError` when the named file cannot be read.
        """
        if self.password_file:
            try:
                return Path(self.password_file).read_text().splitlines()[0].strip()
            except (OSError, IndexError) as exc:
                raise ConfigError("ground", "password_file",
                                  f"cannot read a password from {self.password_file!r}: {exc}") \
                    from None
        return os.environ.get(self.password_env) if self.password_env else None
