"""One row of the fault matrix flown, and the matrix as rows one after the other.

A row (:class:`RowFlight`) is one whole dry run: the stub world in its own process, a MAVLink
relay in front of the follower (and, for ``fence_push``, the carrier), the carrier flown over
MAVLink from here, the follower app in a child process (:mod:`.child`). The injection happens
when the child reports the row's q; the judge (:mod:`.judge`) reads what followed.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import IO

from pymavlink.dialects.v20 import common as mavlink

from aaal_flight.harness.faults.broker import FaultBroker
from aaal_flight.harness.faults.catalogue import SOURCE_FAULTS, FaultSpec, RowResult
from aaal_flight.harness.faults.injectors import (
    CarrierDrag,
    inject_future_stamp,
    inject_spoof_drag,
    spoofed_attitude,
)
from aaal_flight.harness.faults.judge import judge, log_dir_of_row
from aaal_flight.harness.faults.relay import MavlinkRelay
from mocap.base.ports import free_tcp_port, free_udp_port, free_udp_port_pair

# where aaal_flight is imported from (a checkout or site-packages): the child runs that code
PACKAGE_ROOT = Path(__file__).resolve().parents[3]
SIGINT_GRACE_S = 30.0  # after the operator's SIGINT, the app must have ended
HOLD_AT_REST_S = 2.0  # armed in Hold this long counts as at rest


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


class RowFlight:
    """One row in flight: its processes, relays, the injection and what was seen."""

    def __init__(self, spec: FaultSpec, q: int, mopts: MatrixOptions,
                 progress: Callable[[str], None]) -> None:
        from aaal_flight.carrier.flight import FlightSignals
        from aaal_flight.carrier.plan import CarrierFlightConfig
        from aaal_flight.harness.dry_run import DryRunOptions, StubProcess, carrier_config

        self.spec, self.q, self.mopts, self.progress = spec, q, mopts, progress
        self.res = RowResult(spec.name, q, spec.expected_action, spec.bound_s)
        self.row_dir = Path(mopts.log_dir) / f"{spec.name}-q{q}"
        self.row_dir.mkdir(parents=True, exist_ok=True)
        stub_port, self.app_port, self.zenoh_port = (free_udp_port_pair(), free_udp_port(),
                                                     free_tcp_port())
        carrier_port = stub_port + 1
        self.opts = DryRunOptions(source=spec.source, omega_rad_s=mopts.omega_rad_s,
                                  log_dir=str(self.row_dir))
        self.traj = carrier_config(self.opts)
        # the fault matrix still flies the GPS stub (StubProcess's default) with the relay in
        # front of it, so PX4's position is not the mocap here (moving it indoors, an ev-bridge
        # behind the relay, is a follow-up of issue 16)
        self.overrides: list[str] = ["external_vision.enabled=false"]
        self.relay = MavlinkRelay(stub_port, self.app_port)
        self.carrier_relay: MavlinkRelay | None = None
        self.drag: CarrierDrag | None = None
        self.spoof_task: asyncio.Task | None = None  # the mavlink spoof rows
        self.carrier_url_port = carrier_port
        if spec.name == "fence_push":
            self.overrides += [f"safety.fence.x_max_m={mopts.fence_x_max_m}"]
            self.carrier_url_port = free_udp_port()
            self.carrier_relay = MavlinkRelay(carrier_port, self.carrier_url_port)
            self.drag = CarrierDrag((1.0, 0.0), mopts.drag_m_s)
            self.carrier_relay.rewrite = self.drag
        # the dragged carrier leaves its own trajectory on purpose: its tracking abort must wait
        self.carrier_cfg = (CarrierFlightConfig(max_tracking_error_m=20.0)
                            if self.drag is not None else CarrierFlightConfig())
        self.broker: FaultBroker | None = None
        if spec.name == "broker_down":
            self.broker = FaultBroker(self.row_dir / "broker")
        if spec.name == "offboard_refused" and q == 0:
            self.relay.drop_setpoints = True  # nothing the app streams reaches PX4
        self.stub = StubProcess(stub_port, self.zenoh_port, self.opts.mocap_rate_hz,
                                self.opts.camera_rate_hz if spec.source == "camera" else 0.0)
        # the pose-source faults and the frozen loop are injected by the child itself
        self.self_inject = spec.name in SOURCE_FAULTS or spec.name in (
            "loop_frozen", "loop_frozen_long", "descent_to_floor")
        self.thawed = False  # loop_frozen_long: the harness ended the freeze
        self.signals = FlightSignals()
        self.events: dict[str, float] = {}  # the carrier flight's events, first time each
        self.carrier_task: asyncio.Task | None = None
        self.child: asyncio.subprocess.Process | None = None
        self.child_stderr: IO[bytes] | None = None
        self.child_lines: list[dict] = []
        self.child_result: dict = {}
        self.t_inject: float | None = None
        self.operator: list[tuple[float, str]] = []

    async def fly(self) -> RowResult:
        """Start everything, fly until the vehicle is at rest, stop everything, judge."""
        t_wall0 = time.monotonic()
        if self.broker is not None:
            self.broker.start()
            self.overrides += self.broker.overrides()
        await self.relay.start()
        if self.carrier_relay is not None:
            await self.carrier_relay.start()
        await self.stub.start()
        await self._start_child()
        reader = asyncio.create_task(self._read_child())
        waiter = asyncio.create_task(self.child.wait())
        try:
            await self._until_child_ended(waiter)
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(reader, 5.0)
            await self._until_at_rest()
        finally:
            reader.cancel()
            await self._stop()
        res = self.res
        res.log_dir = log_dir_of_row(self.row_dir)
        self.relay.view.changes += self.operator
        judge(self.spec, res, self.relay.view, self.t_inject, self.child_result,
              killed=self.spec.name == "sigkill", stub_final=self.stub.final)
        res.wall_s = time.monotonic() - t_wall0
        return res

    async def _start_child(self) -> None:
        args = {"fault": self.spec.name, "q": self.q, "source": self.spec.source,
                "omega_rad_s": self.mopts.omega_rad_s, "app_port": self.app_port,
                "zenoh_port": self.zenoh_port, "log_dir": str(self.row_dir),
                "overrides": self.overrides, "self_inject": self.self_inject}
        self.child_stderr = open(self.row_dir / "child.stderr", "wb")  # noqa: SIM115 - _stop
        self.child = await asyncio.create_subprocess_exec(
            sys.executable, "-m", "aaal_flight.harness.faults", "child", json.dumps(args),
            stdin=asyncio.subprocess.PIPE, stdout=asyncio.subprocess.PIPE,
            stderr=self.child_stderr, cwd=str(PACKAGE_ROOT))

    def _inject_parent_side(self, t: float) -> None:
        """The faults that go in from here: relay, signal, broker, carrier drag."""
        self.t_inject = t
        name = self.spec.name
        if name == "link_loss":
            self.relay.drop_all = True
        elif name == "offboard_refused":
            self.relay.drop_setpoints = True
            self.relay.send_mode_hold()
        elif name == "sigkill":
            with contextlib.suppress(ProcessLookupError):
                self.child.send_signal(signal.SIGKILL)
        elif name == "broker_down" and self.broker is not None:
            self.broker.kill()
        elif name == "fence_push" and self.drag is not None:
            self.drag.t_active = t
        elif name == "mocap_future_stamp":
            self.spoof_task = asyncio.create_task(asyncio.to_thread(
                inject_future_stamp, self.zenoh_port))
        elif name == "mocap_spoof_drag":
            self.spoof_task = asyncio.create_task(asyncio.to_thread(
                inject_spoof_drag, self.zenoh_port))
        elif name == "mavlink_foreign_sysid":
            self.spoof_task = asyncio.create_task(
                self.relay.spoof_to_app(spoofed_attitude(80.0), 400.0, 2.0))
        elif name == "mavlink_spoof_attitude":
            self.spoof_task = asyncio.create_task(self.relay.spoof_to_app(
                spoofed_attitude(80.0, ids=((1, 1),)), 400.0, 2.0, own_socket=True))
        self.progress(f"{name} q={self.q}: injected")

    async def _read_child(self) -> None:
        """The child's JSON lines: the start gate, its q changes, a self-injection, the result."""
        from aaal_flight.carrier.flight import fly_carrier
        from aaal_flight.edges.vehicle_link import VehicleLinkConfig
        from sim_stub.vehicle_config import default_configs  # the carrier's system id

        assert self.child is not None and self.child.stdout is not None
        while True:
            line = await self.child.stdout.readline()
            if not line:
                return
            try:
                d = json.loads(line)
            except json.JSONDecodeError:
                continue
            self.child_lines.append(d)
            if d.get("phase") == "gate" and self.carrier_task is None:
                self.carrier_task = asyncio.create_task(fly_carrier(
                    VehicleLinkConfig(url=f"udpin://127.0.0.1:{self.carrier_url_port}",
                                      system_id=default_configs(2)[1].system_id),
                    self.traj, self.carrier_cfg, duration_s=self.mopts.row_timeout_s,
                    signals=self.signals,
                    on_event=lambda k, _t: self.events.setdefault(k, time.monotonic())))
                asyncio.create_task(self._open_gate())
            elif "injected" in d:
                self.t_inject = float(d["injected"])
                self.progress(f"{self.spec.name} q={self.q}: injected")
            elif ("q" in d and self.t_inject is None and int(d["q"]) == self.q
                  and not self.self_inject):
                self._inject_parent_side(time.monotonic())
            elif "result" in d:
                self.child_result = d["result"]

    async def _open_gate(self) -> None:
        """Once the carrier is ready (or has given up): start it, then let the app go."""
        t0 = time.monotonic()
        while "ready" not in self.events and time.monotonic() - t0 < 60.0:
            if self.carrier_task is not None and self.carrier_task.done():
                break
            await asyncio.sleep(0.05)
        self.signals.start.set()
        if self.spec.source == "mocap":
            await asyncio.sleep(self.opts.ramp_s + self.opts.settle_after_ramp_s)
        if self.spec.name == "offboard_refused" and self.q == 0:
            self._inject_parent_side(time.monotonic())  # the refusal happens at offboard entry
        assert self.child is not None and self.child.stdin is not None
        with contextlib.suppress(ConnectionError):
            self.child.stdin.write(b"go\n")
            await self.child.stdin.drain()

    async def _until_child_ended(self, waiter: asyncio.Task) -> None:
        """Wait for the app to end; past its time, end it with SIGINT as an operator would."""
        assert self.child is not None
        t0 = time.monotonic()
        t_sigint: float | None = None
        while not waiter.done():
            now = time.monotonic()
            v = self.relay.view
            if (self.spec.name == "loop_frozen_long" and self.t_inject is not None
                    and not self.thawed and not v.armed
                    and v.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND):
                # the vehicle is down: end the 120 s freeze (child.freeze_long), so the row's
                # wall time stays bounded and the app's own ending is seen
                self.thawed = True
                self.operator.append((now, "harness:thaw"))
                assert self.child.stdin is not None
                with contextlib.suppress(ConnectionError):
                    self.child.stdin.write(b"thaw\n")
                    await self.child.stdin.drain()
            limit = (t0 + self.mopts.row_timeout_s if self.t_inject is None
                     else self.t_inject + self.mopts.app_end_s)
            if t_sigint is None and now > limit:
                # the app flies (or holds) on: the operator's Ctrl-C must still end it cleanly
                t_sigint = now
                self.operator.append((now, "operator:SIGINT"))
                with contextlib.suppress(ProcessLookupError):
                    self.child.send_signal(signal.SIGINT)
            elif t_sigint is not None and now - t_sigint > SIGINT_GRACE_S:
                self.res.problems.append(
                    f"the app did not end within {SIGINT_GRACE_S:g} s of SIGINT")
                with contextlib.suppress(ProcessLookupError):
                    self.child.send_signal(signal.SIGKILL)
                await waiter
            await asyncio.sleep(0.05)

    async def _until_at_rest(self) -> None:
        """The vehicle comes to rest: disarmed on the ground, or holding."""
        t_end = time.monotonic() + self.mopts.settle_end_s
        hold_since: float | None = None
        while time.monotonic() < t_end:
            v = self.relay.view
            if not v.armed and v.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND:
                break
            if v.armed and v.mode == "HOLD":
                hold_since = hold_since or time.monotonic()
                if time.monotonic() - hold_since > HOLD_AT_REST_S:
                    break
            else:
                hold_since = None
            await asyncio.sleep(0.05)

    async def _stop(self) -> None:
        self.signals.land.set()
        if self.carrier_task is not None:
            with contextlib.suppress(Exception):
                await asyncio.wait_for(self.carrier_task, 40.0)
        await self.stub.stop()
        self.relay.close()
        if self.carrier_relay is not None:
            self.carrier_relay.close()
        if self.broker is not None:
            self.broker.kill()
        if self.child_stderr is not None:
            self.child_stderr.close()


async def run_row(spec: FaultSpec, q: int, mopts: MatrixOptions,
                  progress: Callable[[str], None] = lambda s: None) -> RowResult:
    """Fly one dry run with ``spec`` injected at the first tick in logic state ``q``."""
    return await RowFlight(spec, q, mopts, progress).fly()


async def run_matrix(rows: list[tuple[FaultSpec, int]], mopts: MatrixOptions,
                     progress: Callable[[str], None] = lambda s: None,
                     row_done: Callable[[RowResult], None] = lambda r: None
                     ) -> list[RowResult]:
    """Run ``rows`` (fault, q) one after the other (each is a whole dry run); ``row_done``
    after each (the progress bar)."""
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
        row_done(r)
    return out
