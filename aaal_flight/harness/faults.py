"""The fault-injection matrix (``aaal faults``): each fault injected in q = 0 and q = 1.

Every row is one dry-run flight against the stub world (``python -m sim_stub run``, its own
process), with the follower app in a child process of its own (``python -m
aaal_flight.harness.faults
child``) so that a frozen event loop or a SIGKILL hits only the app, as it would on a companion
computer. The faults go in through the same interfaces the real parts use:

* **MAVLink**: a UDP relay sits between the stub follower and the app (the stub sends to the
  relay, the relay to the app). It drops all packets (link loss), drops the app's
  SET_ATTITUDE_TARGET (offboard refused), or sends PX4 a mode change as a second GCS would.
  It also *observes* the stub's HEARTBEAT / EXTENDED_SYS_STATE / LOCAL_POSITION_NED, so PX4's
  own reactions (hold, land, disarm) and the final state are timed on the wire, on the same
  monotonic clock as the app.
* **Pose source**: :class:`FaultySource` wraps the app's ``PoseSource`` (mocap or camera) and
  switches it off, repeats the last sample (stuck), garbles (poses metres off, put through
  the mocap source's real ``mocap.streams.ingest.PlausibilityCheck`` as garbage on the wire
  would be),
  delays, interrupts it, turns it into NaN, or hides the marker (camera), from activation on.
* **Process**: the control loop's event loop blocked for 2 s (``time.sleep`` in the child's
  event loop: the loop and everything else in that loop stop, the watchdog thread does not);
  the child killed with SIGKILL.
* **Ground link**: a real mosquitto, killed with SIGKILL.
* **Geofence**: a relay on the carrier's link shifts the carrier's position setpoints toward
  the fence at 1 m/s: the carrier flies off and the follower, tracking it, is dragged along.

The row's injection happens when the app's controller first reports the row's q after offboard
started (the child polls ``app.controller.q`` every 2 ms and prints its q changes).
Library code: nothing here prints; ``aaal_flight.commands.faults`` does.
"""

from __future__ import annotations

import asyncio
import contextlib
import csv
import dataclasses
import json
import math
import os
import random
import shutil
import signal
import socket
import sys
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from aaal_flight.core.types import TargetMeasurement
from mocap.streams.ingest import PlausibilityCheck, PlausibilityConfig
from mocap.streams.schema import PoseMessage

REPO = Path(__file__).resolve().parents[2]

# PX4 custom_mode = main << 16 | sub << 24 (px4_custom_mode.h)
_PX4_MODES = {(6, 0): "OFFBOARD", (4, 3): "HOLD", (4, 6): "LAND", (4, 2): "TAKEOFF",
              (4, 5): "RTL", (4, 4): "MISSION"}
MAV_CMD_DO_SET_MODE = 176


def px4_mode_name(custom_mode: int) -> str:
    main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
    return _PX4_MODES.get((main, sub), _PX4_MODES.get((main, 0), f"MODE({main},{sub})"))


# ------------------------------------------------------------------------ the matrix rows
@dataclass(frozen=True)
class FaultSpec:
    """One fault: where it goes in, what must follow and how soon (from the injection)."""

    name: str
    description: str
    expected_action: str  # what the table says
    accept: tuple[str, ...]  # observation labels that count as the expected action
    bound_s: float  # the time the first accepted observation may take
    end_states: tuple[str, ...] = ("disarmed_on_ground", "holding")
    source: str = "mocap"
    avoid: tuple[str, ...] = ()  # observation labels that must never appear
    qs: tuple[int, ...] = (0, 1)  # the logic states the flight passes through


FAULTS: tuple[FaultSpec, ...] = (
    FaultSpec("mocap_off", "mocap stream stops (no more carrier poses)",
              "LAND (POSE_LOST after pose_abort_s = 0.5 s)", ("app:POSE_LOST",), 0.65),
    FaultSpec("mocap_stuck", "mocap repeats its last sample (same capture time)",
              "LAND (POSE_LOST: the capture time does not advance)", ("app:POSE_LOST",), 0.65),
    FaultSpec("mocap_garbage", "mocap poses jump by metres (a swapped/mislabelled body)",
              "HOLD or LAND (no landing on a garbage pose)",
              ("app:HOLD", "app:LAND"), 1.0, avoid=("app:landed",)),
    FaultSpec("mocap_delayed", "every pose delivered 0.2 s late (true capture time kept)",
              "LIMIT (POSE_COAST: coast on the estimator), no abort", ("app:POSE_COAST",), 0.25,
              end_states=("disarmed_on_ground", "holding")),
    FaultSpec("mocap_intermittent", "mocap drops out 0.25 s in every 0.5 s",
              "LIMIT (POSE_COAST) in each gap, no POSE_LOST abort (gaps < pose_abort_s)",
              ("app:POSE_COAST",), 0.4, avoid=("app:POSE_LOST",)),
    FaultSpec("marker_lost", "camera frames go on, the marker is never detected",
              "HOLD (MARKER_LOST after 0.3 s) then LAND (POSE_LOST)",
              ("app:MARKER_LOST",), 0.35, source="camera",
              # the camera flight approaches at once (the pad is under the follower when
              # offboard starts): it has no q = 0 phase to inject in
              qs=(1,)),
    FaultSpec("nan_pose", "the pose source delivers NaN positions (fresh times)",
              "HOLD or LAND; NaN never reaches PX4", ("app:HOLD", "app:LAND"), 0.65),
    FaultSpec("link_loss", "MAVLink relay drops every packet both ways",
              "PX4 LAND (COM_OF_LOSS_T = 0.5 s → COM_OBL_RC_ACT = land)", ("px4:LAND",), 0.75),
    FaultSpec("offboard_refused", "q=0: setpoints never reach PX4, OFFBOARD refused; q=1: a GCS "
              "switches PX4 to HOLD and setpoints are dropped",
              "app ends the flight; q=0: the shutdown lands, q=1: PX4 keeps the GCS's Hold",
              ("app:ended",), 3.0),
    FaultSpec("loop_frozen", "the app's event loop blocked for 2 s",
              "PX4 HOLD from the watchdog thread (loop_freeze_s = 0.25 s)", ("px4:HOLD",), 0.4),
    FaultSpec("sigkill", "the app process killed with SIGKILL",
              "PX4 LAND (COM_OF_LOSS_T = 0.5 s: nothing streams)", ("px4:LAND",), 0.75),
    FaultSpec("fence_push", "the carrier flies off east at 1.5 m/s toward a fence 0.8 m east "
              "of the start, dragging the follower", "HOLD (FENCE_PREDICTED) before any breach",
              ("app:HOLD",), 2.0,
              avoid=("app:FENCE_BREACH",)),
    FaultSpec("broker_down", "the MQTT broker (ground link) killed with SIGKILL",
              "WARN (GROUND_LINK_LOST); the landing goes on", ("app:GROUND_LINK_LOST",), 3.0),
)
FAULTS_BY_NAME = {f.name: f for f in FAULTS}
# The CI subset (tests/aaal_flight/harness/test_matrix_rows.py, ``aaal faults --ci``): one row per
# mechanism — pose source, MAVLink relay, frozen loop, killed process — ~25 s each.
CI_ROWS: tuple[tuple[str, int], ...] = (("mocap_off", 1), ("nan_pose", 0), ("link_loss", 1),
                                        ("loop_frozen", 1), ("sigkill", 0))
SOURCE_FAULTS = {"mocap_off": "off", "mocap_stuck": "stuck", "mocap_garbage": "garbage",
                 "mocap_delayed": "delayed", "mocap_intermittent": "intermittent",
                 "marker_lost": "marker_lost", "nan_pose": "nan"}


@dataclass
class RowResult:
    fault: str
    q: int
    expected_action: str
    time_bound_s: float
    observed_action: str = ""
    reaction_time_s: float | None = None
    end_state: str = ""
    log_complete: bool = False
    passed: bool = False
    problems: list[str] = field(default_factory=list)
    observations: list[tuple[float, str]] = field(default_factory=list)
    log_dir: str = ""
    wall_s: float = 0.0
    retried_after: list[str] = field(default_factory=list)  # a first attempt never injected

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


# ------------------------------------------------------------------------ pose-source wrapper
class FaultySource:
    """A ``PoseSource`` in front of the real one that turns into a fault when activated."""

    MODES = ("off", "stuck", "garbage", "delayed", "intermittent", "nan", "marker_lost")

    def __init__(self, inner, mode: str, clock: Callable[[], float] = time.monotonic,
                 delay_s: float = 0.2, gap_s: float = 0.25, period_s: float = 0.5,
                 garbage_m: float = 2.0, seed: int = 0,
                 plausibility: PlausibilityConfig | None = None) -> None:
        if mode not in self.MODES:
            raise ValueError(f"FaultySource mode {mode!r}, expected one of {self.MODES}")
        self.inner = inner
        self.mode = mode
        self.clock = clock
        self.delay_s, self.gap_s, self.period_s, self.garbage_m = delay_s, gap_s, period_s, \
            garbage_m
        self._rng = np.random.default_rng(seed)
        self.t_active: float | None = None
        self._frozen: dict[str, Any] = {}
        self._last: TargetMeasurement | None = None
        self._delayed: deque[TargetMeasurement] = deque()
        self._t_released: float | None = None
        self.emitted = 0
        self.rejected = 0
        self._check = PlausibilityCheck(plausibility) if plausibility is not None else None
        self._accepted: PoseMessage | None = None

    def activate(self, t_s: float) -> None:
        self.t_active = t_s
        self._frozen = dict(self.inner.status())
        if self._last is not None:
            self._accepted = PoseMessage(body="pad", t_capture_s=self._last.t_meas_s,
                                         p_enu_m=tuple(self._last.p_enu_m),
                                         q_wxyz=(1.0, 0.0, 0.0, 0.0))

    async def start(self) -> None:
        await self.inner.start()

    async def stop(self) -> None:
        await self.inner.stop()

    def drain(self) -> list[TargetMeasurement]:
        got = self.inner.drain()
        if self.t_active is None:
            if got:
                self._last = got[-1]
            return got
        now = self.clock()
        m = self.mode
        out: list[TargetMeasurement] = []
        if m in ("off", "marker_lost"):
            out = []
        elif m == "stuck":
            if got and self._last is not None:
                out = [self._last for _ in got]  # the same sample again, same capture time
        elif m == "garbage":
            # garbage on the wire meets the mocap source's real plausibility check first
            for g in got:
                p = g.p_enu_m + self._rng.uniform(-self.garbage_m, self.garbage_m, 3)
                msg = PoseMessage(body="pad", t_capture_s=g.t_meas_s, p_enu_m=tuple(p),
                                  q_wxyz=(1.0, 0.0, 0.0, 0.0))
                if self._check is None or self._check(self._accepted, msg) is None:
                    self._accepted = msg
                    out.append(TargetMeasurement(t_meas_s=g.t_meas_s, p_enu_m=p))
                else:
                    self.rejected += 1
            if out:
                self._t_released = out[-1].t_meas_s
        elif m == "nan":
            out = [TargetMeasurement(t_meas_s=g.t_meas_s, p_enu_m=np.full(3, np.nan))
                   for g in got]
        elif m == "delayed":
            self._delayed.extend(got)
            while self._delayed and now - self._delayed[0].t_meas_s >= self.delay_s:
                out.append(self._delayed.popleft())
            if out:
                self._t_released = out[-1].t_meas_s
        elif m == "intermittent":
            phase = (now - self.t_active) % self.period_s
            out = [] if phase < self.gap_s else got
            if out:
                self._t_released = out[-1].t_meas_s
        self.emitted += len(out)
        return out

    def status(self) -> dict[str, float | int | bool | None]:
        st = dict(self.inner.status())
        if self.t_active is None:
            return st
        m = self.mode
        if m in ("off", "stuck"):
            st["t_pose_s"] = self._frozen.get("t_pose_s")
        elif m == "marker_lost":
            st["t_pose_s"] = self._frozen.get("t_pose_s")
            st["t_marker_s"] = self._frozen.get("t_marker_s")
        elif m in ("delayed", "intermittent", "garbage"):
            st["t_pose_s"] = self._t_released if self._t_released is not None \
                else self._frozen.get("t_pose_s")
        st["fault"] = m
        return st


# ------------------------------------------------------------------------ MAVLink relay
class _Side(asyncio.DatagramProtocol):
    def __init__(self, on_packet: Callable[[bytes, tuple], None]) -> None:
        self.on_packet = on_packet
        self.transport: asyncio.DatagramTransport | None = None

    def connection_made(self, transport) -> None:
        self.transport = transport

    def datagram_received(self, data: bytes, addr: tuple) -> None:
        self.on_packet(data, addr)


@dataclass
class VehicleView:
    """What the relay saw of the stub vehicle (monotonic receive times)."""

    mode: str = "UNKNOWN"
    armed: bool = False
    landed_state: int = 0  # MAV_LANDED_STATE
    p_enu_m: tuple[float, float, float] = (math.nan, math.nan, math.nan)
    t_last_s: float | None = None
    changes: list[tuple[float, str]] = field(default_factory=list)  # (t, "px4:HOLD"/...)
    acks: list[tuple[float, str]] = field(default_factory=list)  # COMMAND_ACKs, diagnosis


class MavlinkRelay:
    """UDP relay stub ⇄ app on loopback that can drop, rewrite and observe MAVLink.

    The stub sends to ``stub_port`` (the relay); the relay sends from its own socket to the
    app's ``app_port``, and the app answers to that socket. ``rewrite`` may return a new packet
    for an app→stub message (``None``: unchanged).
    """

    def __init__(self, stub_port: int, app_port: int, host: str = "127.0.0.1") -> None:
        self.stub_port, self.app_port, self.host = stub_port, app_port, host
        self.drop_all = False
        self.drop_setpoints = False
        self.rewrite: Callable[[Any], bytes | None] | None = None
        self.view = VehicleView()
        self.dropped = 0
        self._stub_addr: tuple | None = None
        self._stub_side: _Side | None = None
        self._app_side: _Side | None = None
        self._from_stub = mavlink.MAVLink(None)
        self._from_app = mavlink.MAVLink(None)
        for p in (self._from_stub, self._from_app):
            p.robust_parsing = True
        self._gcs = mavlink.MAVLink(None, srcSystem=250, srcComponent=190)
        self._watch = mavlink.MAVLink(None)
        self._watch.robust_parsing = True
        self._sp_times: deque[float] = deque(maxlen=300)

    async def start(self) -> None:
        loop = asyncio.get_running_loop()
        _, self._stub_side = await loop.create_datagram_endpoint(
            lambda: _Side(self._on_stub), local_addr=(self.host, self.stub_port))
        _, self._app_side = await loop.create_datagram_endpoint(
            lambda: _Side(self._on_app), local_addr=(self.host, 0))

    def close(self) -> None:
        for side in (self._stub_side, self._app_side):
            if side is not None and side.transport is not None:
                side.transport.close()

    def _on_stub(self, data: bytes, addr: tuple) -> None:
        self._stub_addr = addr
        self._observe(data)
        if self.drop_all:
            self.dropped += 1
            return
        self._app_side.transport.sendto(data, (self.host, self.app_port))

    def _on_app(self, data: bytes, addr: tuple) -> None:
        if self._stub_addr is None:
            return
        if self.drop_all:
            self.dropped += 1
            return
        self._watch_app(data)
        if self.drop_setpoints or self.rewrite is not None:
            out = bytearray()
            with contextlib.suppress(Exception):
                msgs = self._from_app.parse_buffer(data) or []
                for m in msgs:
                    if self.drop_setpoints and m.get_type() == "SET_ATTITUDE_TARGET":
                        self.dropped += 1
                        continue
                    new = self.rewrite(m) if self.rewrite is not None else None
                    out += new if new is not None else m.get_msgbuf()
                data = bytes(out)
            if not data:
                return
        self._stub_side.transport.sendto(data, self._stub_addr)

    def _watch_app(self, data: bytes) -> None:
        """For diagnosis: the setpoint stream's gaps before each mode command (PX4 refuses
        OFFBOARD after a gap > 0.5 s in the last second)."""
        now = time.monotonic()
        with contextlib.suppress(Exception):
            for m in self._watch.parse_buffer(data) or []:
                kind = m.get_type()
                if kind == "SET_ATTITUDE_TARGET":
                    self._sp_times.append(now)
                elif kind == "COMMAND_LONG" and m.command == MAV_CMD_DO_SET_MODE:
                    recent = [t for t in self._sp_times if now - t < 1.2] + [now]
                    gap = max((b - a for a, b in zip(recent, recent[1:], strict=False)),
                              default=math.inf)
                    self.view.acks.append((now, f"set_mode({int(m.param2)}): {len(recent) - 1}"
                                                f" setpoints in 1.2 s, max gap {gap:.3f} s"))

    def _observe(self, data: bytes) -> None:
        now = time.monotonic()
        try:
            msgs = self._from_stub.parse_buffer(data) or []
        except Exception:  # noqa: BLE001 - a bad packet is the app's problem, not ours
            return
        v = self.view
        for m in msgs:
            kind = m.get_type()
            if kind == "HEARTBEAT":
                mode = px4_mode_name(m.custom_mode)
                armed = bool(m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
                if mode != v.mode:
                    v.changes.append((now, f"px4:{mode}"))
                if armed != v.armed:
                    v.changes.append((now, "px4:armed" if armed else "px4:disarmed"))
                v.mode, v.armed = mode, armed
            elif kind == "COMMAND_ACK":
                v.acks.append((now, f"ack:{m.command}={m.result}"))
            elif kind == "EXTENDED_SYS_STATE":
                v.landed_state = int(m.landed_state)
            elif kind == "LOCAL_POSITION_NED":
                v.p_enu_m = (float(m.y), float(m.x), -float(m.z))
            v.t_last_s = now

    def send_mode_hold(self) -> None:
        """DO_SET_MODE AUTO_LOITER to the stub, as a second GCS (or an RC switch) would."""
        msg = self._gcs.command_long_encode(1, 1, MAV_CMD_DO_SET_MODE, 0, 1 | 128, 4, 3,
                                            0, 0, 0, 0)
        if self._stub_addr is not None:
            self._stub_side.transport.sendto(msg.pack(self._gcs), self._stub_addr)


class CarrierDrag:
    """Rewrites the carrier's position setpoints: an offset growing at ``speed_m_s`` along
    ``direction`` from activation, so the carrier really flies off (its own controller)."""

    def __init__(self, direction_enu: tuple[float, float] = (1.0, 0.0), speed_m_s: float = 1.0
                 ) -> None:
        self.direction = np.array(direction_enu) / np.hypot(*direction_enu)
        self.speed = speed_m_s
        self.t_active: float | None = None
        self._mav = mavlink.MAVLink(None)

    def __call__(self, m) -> bytes | None:
        if self.t_active is None or m.get_type() != "SET_POSITION_TARGET_LOCAL_NED":
            return None
        d = self.speed * (time.monotonic() - self.t_active) * self.direction  # ENU
        self._mav.srcSystem, self._mav.srcComponent = m.get_srcSystem(), m.get_srcComponent()
        self._mav.seq = m.get_seq()
        m.x += float(d[1])  # north
        m.y += float(d[0])  # east
        m.vx, m.vy = m.vx + self.speed * float(self.direction[1]), \
            m.vy + self.speed * float(self.direction[0])
        return m.pack(self._mav, force_mavlink1=False)


# ------------------------------------------------------------------------ one row
@dataclass(frozen=True)
class MatrixOptions:
    log_dir: str = "logs/faults"
    omega_rad_s: float = 0.6
    row_timeout_s: float = 90.0
    app_end_s: float = 20.0  # after the injection: then the operator's SIGINT ends the app
    settle_end_s: float = 20.0  # after the app ended: time for the vehicle to come to rest
    # fence_push: the fence's east side (the carrier's circle spans x in [-2, 0] m, the
    # follower starts at x = 0) and the speed the carrier is dragged east with
    fence_x_max_m: float = 0.8
    drag_m_s: float = 1.5


def _free_udp_pair() -> int:
    """A UDP port p with p + 1 free too (the stub uses base and base + 1)."""
    for _ in range(50):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            p = s.getsockname()[1]
        if p >= 65535:
            continue
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s2:
            try:
                s2.bind(("127.0.0.1", p + 1))
            except OSError:
                continue
        return p
    raise RuntimeError("no free pair of UDP ports")


def _free_udp() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _free_tcp() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class _Broker:
    """A real mosquitto with the shipped test users (config/mosquitto)."""

    def __init__(self, directory: Path) -> None:
        from aaal_flight.ground.mosquitto import broker_conf_text, free_port, local_broker_user
        self.dir = directory
        self.dir.mkdir(parents=True, exist_ok=True)
        shipped = REPO / "config" / "mosquitto"
        shutil.copy(shipped / "test.passwd", self.dir / "passwd")
        shutil.copy(shipped / "test.acl", self.dir / "acl")
        (self.dir / "vehicle.password").write_text("aaal-test-vehicle\n")
        self.port = free_port()
        self.conf = self.dir / "mosquitto.conf"
        self.conf.write_text(broker_conf_text(
            port=self.port, password_file=str(self.dir / "passwd"),
            acl_file=str(self.dir / "acl"), run_as_user=local_broker_user()))
        self.proc = None

    def start(self) -> None:
        from aaal_flight.ground.mosquitto import start_broker
        self.proc = start_broker(self.conf, port=self.port, log_path=self.dir / "broker.log")

    def kill(self) -> None:
        from aaal_flight.ground.mosquitto import stop_broker
        if self.proc is not None:
            stop_broker(self.proc, kill=True)
            self.proc = None

    def overrides(self) -> list[str]:
        return ["ground.enabled=true", f"ground.port={self.port}", "ground.host=\"127.0.0.1\"",
                "ground.vehicle_id=\"faults\"", "ground.username=\"vehicle\"",
                f"ground.password_file=\"{self.dir / 'vehicle.password'}\"",
                "ground.reconnect_min_s=0.05", "ground.reconnect_max_s=0.5"]


async def run_row(spec: FaultSpec, q: int, mopts: MatrixOptions,
                  progress: Callable[[str], None] = lambda s: None) -> RowResult:
    """Fly one dry run with ``spec`` injected at the first tick in logic state ``q``."""
    from aaal_flight.carrier.flight import CarrierFlightConfig, FlightSignals, fly_carrier
    from aaal_flight.edges.vehicle_link import VehicleLinkConfig
    from aaal_flight.harness.dry_run import DryRunOptions, StubProcess, carrier_config

    t_wall0 = time.monotonic()
    res = RowResult(spec.name, q, spec.expected_action, spec.bound_s)
    row_dir = Path(mopts.log_dir) / f"{spec.name}-q{q}"
    row_dir.mkdir(parents=True, exist_ok=True)
    stub_port, app_port, zport = _free_udp_pair(), _free_udp(), _free_tcp()
    carrier_port = stub_port + 1
    opts = DryRunOptions(source=spec.source, omega_rad_s=mopts.omega_rad_s, log_dir=str(row_dir))
    traj = carrier_config(opts)
    overrides: list[str] = []
    relay = MavlinkRelay(stub_port, app_port)
    carrier_relay: MavlinkRelay | None = None
    drag: CarrierDrag | None = None
    carrier_url_port = carrier_port
    if spec.name == "fence_push":
        overrides += [f"safety.fence.x_max_m={mopts.fence_x_max_m}"]
        carrier_url_port = _free_udp()
        carrier_relay = MavlinkRelay(carrier_port, carrier_url_port)
        drag = CarrierDrag((1.0, 0.0), mopts.drag_m_s)
        carrier_relay.rewrite = drag
    # the dragged carrier leaves its own trajectory on purpose: its tracking abort must wait
    carrier_cfg = (CarrierFlightConfig(max_tracking_error_m=20.0) if drag is not None
                   else CarrierFlightConfig())
    broker: _Broker | None = None
    if spec.name == "broker_down":
        broker = _Broker(row_dir / "broker")
        broker.start()
        overrides += broker.overrides()
    if spec.name == "offboard_refused" and q == 0:
        relay.drop_setpoints = True  # nothing the app streams reaches PX4
    stub = StubProcess(stub_port, zport, opts.mocap_rate_hz,
                       opts.camera_rate_hz if spec.source == "camera" else 0.0)
    await relay.start()
    if carrier_relay is not None:
        await carrier_relay.start()
    await stub.start()
    child_args = {"fault": spec.name, "q": q, "source": spec.source,
                  "omega_rad_s": mopts.omega_rad_s, "app_port": app_port, "zenoh_port": zport,
                  "log_dir": str(row_dir), "overrides": overrides,
                  "self_inject": spec.name in SOURCE_FAULTS or spec.name == "loop_frozen"}
    err = open(row_dir / "child.stderr", "wb")  # noqa: SIM115 - closed below
    child = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "aaal_flight.harness.faults", "child", json.dumps(child_args),
        stdin=asyncio.subprocess.PIPE, stdout=asyncio.subprocess.PIPE, stderr=err,
        cwd=str(REPO))
    signals = FlightSignals()
    events: dict[str, float] = {}
    carrier_task: asyncio.Task | None = None
    t_inject: float | None = None
    child_lines: list[dict] = []
    child_result: dict = {}

    def inject_parent_side(t: float) -> None:
        nonlocal t_inject
        t_inject = t
        name = spec.name
        if name == "link_loss":
            relay.drop_all = True
        elif name == "offboard_refused":
            relay.drop_setpoints = True
            relay.send_mode_hold()
        elif name == "sigkill":
            with contextlib.suppress(ProcessLookupError):
                child.send_signal(signal.SIGKILL)
        elif name == "broker_down" and broker is not None:
            broker.kill()
        elif name == "fence_push" and drag is not None:
            drag.t_active = t
        progress(f"{name} q={q}: injected")

    async def read_child() -> None:
        nonlocal t_inject, child_result, carrier_task
        assert child.stdout is not None
        while True:
            line = await child.stdout.readline()
            if not line:
                return
            try:
                d = json.loads(line)
            except json.JSONDecodeError:
                continue
            child_lines.append(d)
            if d.get("phase") == "gate" and carrier_task is None:
                carrier_task = asyncio.create_task(fly_carrier(
                    VehicleLinkConfig(url=f"udpin://0.0.0.0:{carrier_url_port}"), traj,
                    carrier_cfg, duration_s=mopts.row_timeout_s, signals=signals,
                    on_event=lambda k, _t: events.setdefault(k, time.monotonic())))
                asyncio.create_task(open_gate())
            elif "injected" in d:
                t_inject = float(d["injected"])
                progress(f"{spec.name} q={q}: injected")
            elif "q" in d and t_inject is None and int(d["q"]) == q \
                    and not child_args["self_inject"]:
                inject_parent_side(time.monotonic())
            elif "result" in d:
                child_result = d["result"]

    async def open_gate() -> None:
        t0 = time.monotonic()
        while "ready" not in events and time.monotonic() - t0 < 60.0:
            if carrier_task is not None and carrier_task.done():
                break
            await asyncio.sleep(0.05)
        signals.start.set()
        if spec.source == "mocap":
            await asyncio.sleep(opts.ramp_s + opts.settle_after_ramp_s)
        if spec.name == "offboard_refused" and q == 0:
            inject_parent_side(time.monotonic())  # the refusal happens at offboard entry
        assert child.stdin is not None
        with contextlib.suppress(ConnectionError):
            child.stdin.write(b"go\n")
            await child.stdin.drain()

    reader = asyncio.create_task(read_child())
    waiter = asyncio.create_task(child.wait())
    operator: list[tuple[float, str]] = []
    try:
        t0 = time.monotonic()
        t_sigint: float | None = None
        while not waiter.done():
            now = time.monotonic()
            limit = t0 + mopts.row_timeout_s if t_inject is None else t_inject + mopts.app_end_s
            if t_sigint is None and now > limit:
                # the app flies (or holds) on: the operator's Ctrl-C must still end it cleanly
                t_sigint = now
                operator.append((now, "operator:SIGINT"))
                with contextlib.suppress(ProcessLookupError):
                    child.send_signal(signal.SIGINT)
            elif t_sigint is not None and now - t_sigint > 30.0:
                res.problems.append("the app did not end within 30 s of SIGINT")
                with contextlib.suppress(ProcessLookupError):
                    child.send_signal(signal.SIGKILL)
                await waiter
            await asyncio.sleep(0.05)
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(reader, 5.0)
        # the vehicle comes to rest: disarmed on the ground, or holding
        t_end = time.monotonic() + mopts.settle_end_s
        hold_since: float | None = None
        while time.monotonic() < t_end:
            v = relay.view
            if not v.armed and v.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND:
                break
            if v.armed and v.mode == "HOLD":
                hold_since = hold_since or time.monotonic()
                if time.monotonic() - hold_since > 2.0:
                    break
            else:
                hold_since = None
            await asyncio.sleep(0.05)
    finally:
        reader.cancel()
        signals.land.set()
        if carrier_task is not None:
            with contextlib.suppress(Exception):
                await asyncio.wait_for(carrier_task, 40.0)
        await stub.stop()
        relay.close()
        if carrier_relay is not None:
            carrier_relay.close()
        if broker is not None:
            broker.kill()
        err.close()
    res.log_dir = _log_dir(row_dir)
    relay.view.changes += operator
    _judge(spec, res, relay.view, t_inject, child_result, killed=spec.name == "sigkill")
    res.wall_s = time.monotonic() - t_wall0
    return res


def _log_dir(row_dir: Path) -> str:
    dirs = sorted(p for p in row_dir.iterdir() if p.is_dir() and (p / "events.jsonl").exists())
    return str(dirs[-1]) if dirs else ""


def _end_state(v: VehicleView) -> str:
    if not v.armed and v.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND:
        return "disarmed_on_ground"
    if v.armed and v.mode == "HOLD" and v.landed_state == mavlink.MAV_LANDED_STATE_IN_AIR:
        return "holding"
    return f"{'armed' if v.armed else 'disarmed'} {v.mode} landed_state={v.landed_state}"


def _app_observations(events: list[dict]) -> list[tuple[float, str]]:
    out: list[tuple[float, str]] = []
    for e in events:
        t, kind = float(e.get("t_s", math.nan)), e.get("kind")
        if kind == "supervisor":
            out.append((t, f"app:{e.get('action')}"))
            out += [(t, f"app:{a}") for a in e.get("activated", [])]
        elif kind in ("error", "crash", "aborted_before_flight", "touchdown_timeout"):
            out.append((t, "app:ended"))
        elif kind == "landed":
            out.append((t, "app:landed"))
        elif kind == "offboard_lost":
            out.append((t, "app:ended"))
    return out


def check_log(log_dir: str, killed: bool, t_kill_s: float | None = None) -> list[str]:
    """Problems with a flight log: events/ticks unreadable, ticks not up to the end, no summary
    (a SIGKILLed app: everything up to the kill, the last line possibly cut)."""
    problems: list[str] = []
    d = Path(log_dir)
    if not log_dir or not (d / "events.jsonl").exists():
        return ["no flight log"]
    lines = (d / "events.jsonl").read_text().splitlines()
    events = []
    for i, line in enumerate(lines):
        try:
            events.append(json.loads(line))
        except json.JSONDecodeError:
            if not (killed and i == len(lines) - 1):
                problems.append(f"events.jsonl line {i + 1} unreadable")
    ticks: list[float] = []
    with contextlib.suppress(FileNotFoundError), open(d / "ticks.csv", newline="") as f:
        rows = list(csv.reader(f))
        for i, r in enumerate(rows[1:]):
            try:
                ticks.append(float(r[0]))
            except (ValueError, IndexError):
                if not (killed and i == len(rows) - 2):
                    problems.append(f"ticks.csv row {i + 2} unreadable")
    kinds = [e.get("kind") for e in events]
    if killed:
        if t_kill_s is not None and ticks and t_kill_s - ticks[-1] > 0.1:
            problems.append(f"last tick {t_kill_s - ticks[-1]:.3f} s before the kill")
    else:
        if not kinds or kinds[-1] != "summary":
            problems.append("no summary event at the end")
        t_last = max((float(e["t_s"]) for e in events if e.get("kind") not in ("summary",
                      "shutdown_land")), default=None)
        if ticks and t_last is not None and t_last - ticks[-1] > 0.1 and "offboard" in kinds:
            problems.append(f"ticks end {t_last - ticks[-1]:.2f} s before the last event")
    if "offboard" in kinds and not ticks:
        problems.append("offboard started but no ticks logged")
    return problems


def _judge(spec: FaultSpec, res: RowResult, view: VehicleView, t_inject: float | None,
           child_result: dict, killed: bool) -> None:
    from aaal_flight.log.writer import read_events
    events = read_events(res.log_dir) if res.log_dir else []
    obs = sorted(_app_observations(events) + view.changes)
    res.end_state = _end_state(view)
    if t_inject is None:
        res.problems.append(f"q = {res.q} was never reached: fault not injected")
        ended = [e.get("text", "") for e in events if e.get("kind") in ("crash", "error",
                                                                        "aborted_before_flight")]
        res.problems += [f"app: {t[:160]}" for t in ended]
        res.observations = [(round(t, 3), o) for t, o in sorted(obs + view.acks)][-20:]
        return
    after = [(t - t_inject, o) for t, o in obs if t >= t_inject - 1e-3]
    res.observations = [(round(dt, 3), o) for dt, o in after][:25]
    hit = next(((dt, o) for dt, o in after if o in spec.accept), None)
    if hit is None:
        res.observed_action = ", ".join(sorted({o for _, o in after})) or "nothing"
        res.problems.append(f"none of {spec.accept} observed")
    else:
        res.reaction_time_s = max(0.0, hit[0])
        res.observed_action = hit[1]
        if hit[0] > spec.bound_s:
            res.problems.append(f"{hit[1]} after {hit[0]:.3f} s > bound {spec.bound_s:g} s")
    for dt, o in after:
        if o in spec.avoid:
            res.problems.append(f"{o} at +{dt:.2f} s")
    if res.end_state not in spec.end_states:
        res.problems.append(f"vehicle ended {res.end_state}, expected one of {spec.end_states}")
    log_problems = check_log(res.log_dir, killed, t_inject if killed else None)
    res.log_complete = not log_problems
    res.problems += log_problems
    res.passed = not res.problems


async def run_matrix(rows: list[tuple[FaultSpec, int]], mopts: MatrixOptions,
                     progress: Callable[[str], None] = lambda s: None) -> list[RowResult]:
    """Run ``rows`` (fault, q) one after the other (each is a whole dry run)."""
    out = []
    for spec, q in rows:
        progress(f"{spec.name} q={q}: flying")
        r = await run_row(spec, q, mopts, progress)
        if r.reaction_time_s is None and any("never reached" in p for p in r.problems):
            # the flight never got to the row's q (e.g. OFFBOARD refused on a loaded machine):
            # fly it once more, and say so in the row
            progress(f"{spec.name} q={q}: not injected ({r.problems}); flying again")
            first = r.problems + [f"{t:.3f} {o}" for t, o in r.observations if "set_mode" in o]
            r = await run_row(spec, q, mopts, progress)
            r.retried_after = first
        progress(f"{spec.name} q={q}: {'PASS' if r.passed else 'FAIL'} "
                 f"{r.observed_action} {r.reaction_time_s} {r.problems}")
        out.append(r)
    return out


# ------------------------------------------------------------------------ the child (the app)
async def _child(args: dict) -> dict:
    from aaal_flight.follower.app import FlightApp
    from aaal_flight.harness.dry_run import (
        DryRunOptions,
        carrier_config,
        carrier_path,
        flight_config,
    )

    opts = DryRunOptions(source=args["source"], omega_rad_s=args["omega_rad_s"],
                         log_dir=args["log_dir"], overrides=tuple(args["overrides"]))
    cfg = flight_config(opts, args["app_port"], args["zenoh_port"])
    traj = carrier_config(opts)

    def say(**d: Any) -> None:
        sys.stdout.write(json.dumps(d) + "\n")
        sys.stdout.flush()

    async def gate() -> None:
        say(phase="gate", t=time.monotonic())
        await asyncio.to_thread(sys.stdin.readline)

    app = FlightApp(cfg, log_dir=opts.log_dir, label=f"faults-{args['fault']}-q{args['q']}",
                    carrier_path_enu_m=carrier_path(traj), start_gate=gate)
    faulty: FaultySource | None = None
    mode = SOURCE_FAULTS.get(args["fault"])
    if mode is not None:
        faulty = FaultySource(app.source, mode, app.clock, seed=random.randrange(1 << 30),
                              plausibility=cfg.mocap.plausibility)
        app.source = faulty

    async def watch_q() -> None:
        last = None
        injected = False
        while True:
            # the controller reports q on its ticks: before the first one q is only the
            # initial value (and the loop watchdog is not armed yet)
            if app._t_landing_start is not None and app.result.ticks > 0:
                q = app.controller.q
                if q != last:
                    say(q=q, t=time.monotonic())
                    last = q
                if q == args["q"] and not injected and args["self_inject"]:
                    injected = True
                    t = time.monotonic()
                    if faulty is not None:
                        faulty.activate(app.clock())
                        say(injected=t)
                    elif args["fault"] == "loop_frozen":
                        say(injected=t)
                        time.sleep(2.0)  # the event loop (and the control loop in it) stops
            await asyncio.sleep(0.002)

    watcher = asyncio.create_task(watch_q())
    try:
        result = await app.run()
    finally:
        watcher.cancel()
    return result.as_dict()


def child_main(argv: list[str]) -> int:
    args = json.loads(argv[0])
    res = asyncio.run(_child(args))
    sys.stdout.write(json.dumps({"result": res}, default=str) + "\n")
    sys.stdout.flush()
    return 0


if __name__ == "__main__":
    if len(sys.argv) >= 3 and sys.argv[1] == "child":
        os.environ.setdefault("PYTHONUNBUFFERED", "1")
        raise SystemExit(child_main(sys.argv[2:]))
    raise SystemExit("usage: python -m aaal_flight.harness.faults child ARGS_JSON "
                     "(use aaal faults)")
