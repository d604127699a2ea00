"""The vehicle link's configuration: the connection URL, timeouts, the PX4 parameters the flight
relies on, and the MAVLink ids of the one autopilot the link accepts."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from aaal_flight.edges.mavlink_gate import parse_peer
from mocap.base.tomlconf import bounds, positive


@dataclass(frozen=True)
class PX4Params:
    """PX4 parameters the flight depends on: set before arming, read back and checked."""

    com_of_loss_t_s: float = field(default=0.5, metadata=bounds(0.1, 5.0))
    # COM_OBL_RC_ACT: 0 position, 1 altitude, 2 manual, 3 return, 4 land, 5 hold
    com_obl_rc_act: int = field(default=5, metadata=bounds(0, 7))
    # Check the controller's hover-thrust model against PX4's MPC_THR_HOVER (0: do not check).
    thr_hover_tolerance: float = field(default=0.1, metadata=bounds(0.0, 1.0))


@dataclass(frozen=True)
class VehicleLinkConfig:
    # MAVSDK connection URL. A listener (udpin/tcpin) names one interface: a wildcard
    # (0.0.0.0, ::, empty) is refused unless listen_any_interface (docs/safety.md).
    url: str = "udpin://127.0.0.1:14540"
    listen_any_interface: bool = False
    # The autopilot's address, "HOST:PORT" or "HOST": only its datagrams reach MAVSDK (a gate,
    # edges/mavlink_gate.py; without a port the source of its first HEARTBEAT is pinned).
    # Empty: no gate, MAVSDK takes whatever reaches its port. Needs a udpin:// url.
    peer: str = ""
    connect_timeout_s: float = field(default=10.0, metadata=positive())
    health_timeout_s: float = field(default=15.0, metadata=positive())
    command_timeout_s: float = field(default=5.0, metadata=positive())
    telemetry_rate_hz: float = field(default=50.0, metadata=bounds(1.0, 500.0))
    params: PX4Params = field(default_factory=PX4Params)
    arm: Literal["app", "operator"] = "app"
    takeoff_altitude_m: float = field(default=1.5, metadata=bounds(0.3, 20.0))
    # PX4 wants a setpoint stream before it enters offboard; the stub asks for 1 s of it
    # measured on its own clock, so exactly 1 s here lost the race under load (a dry run in the
    # full suite was refused with MAV_RESULT 2): keep a margin over what the vehicle requires
    offboard_prestream_s: float = field(default=1.5, metadata=bounds(1.1, 5.0))
    # a refused OFFBOARD request is asked again, the stream going on between (start_offboard)
    offboard_attempts: int = field(default=3, metadata=bounds(1, 10))
    offboard_retry_s: float = field(default=1.0, metadata=bounds(0.1, 5.0))
    # at q = 2: "disarm" (the follower rests on the pad), "land" (PX4 land mode) or "hold"
    on_landed: Literal["disarm", "land", "hold"] = "disarm"
    # The vehicle's MAVLink ids (PX4's MAV_SYS_ID, and MAV_COMP_ID_AUTOPILOT1 = 1): only this
    # autopilot is connected to, and telemetry from any other system or component (compid 0
    # included) is ignored and counted, never obeyed.
    # A KILL that PX4 refused (after retries) escalates to flight termination only if allowed.
    flight_termination: bool = False
    system_id: int = field(default=1, metadata=bounds(1, 255))
    component_id: int = field(default=1, metadata=bounds(1, 255))

    def __post_init__(self) -> None:
        check_listener("url", self.url, self.listen_any_interface)
        scheme, _, port = split_url(self.url)
        if self.peer:
            if scheme != "udpin" or port is None:
                raise ValueError(f"peer {self.peer!r} needs url = 'udpin://ADDRESS:PORT' (the "
                                 f"gate listens there), got url {self.url!r}")
            parse_peer(self.peer)


# what a listener's host may not be: every interface
WILDCARDS = ("", "0.0.0.0", "::", "[::]")


def check_listener(key: str, url: str, any_interface_allowed: bool) -> None:
    """Refuse a MAVSDK listener (udpin/tcpin) on every interface, unless allowed: it takes
    datagrams from any host on any network the machine is on (ValueError naming ``key``)."""
    scheme, host, _ = split_url(url)
    if scheme in ("udpin", "tcpin") and host in WILDCARDS and not any_interface_allowed:
        raise ValueError(
            f"{key} {url!r} listens on every interface (any host on any network can send to "
            f"it); expected {scheme}://ADDRESS:PORT with the address of one interface "
            f"(127.0.0.1 for a link on this machine), or listen_any_interface = true")


def split_url(url: str) -> tuple[str, str, int | None]:
    """``scheme://host:port`` → (scheme, host, port or None); other URLs (serial) → host ''."""
    scheme, sep, rest = url.partition("://")
    if not sep:
        return url, "", None
    host, colon, port = rest.rpartition(":")
    if not colon:
        return scheme, rest, None
    return scheme, host, int(port) if port.isdigit() else None

