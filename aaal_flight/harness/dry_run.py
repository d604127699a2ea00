"""The dry run: the whole flight against the stub world, over real MAVLink and real Zenoh.

One command a team runs before every flight (``aaal dry-run``):

1. start the stub world in its own process (``python -m sim_stub run``): follower (system 1)
   and carrier (system 2), indoor PX4s without GNSS (EKF2 set up for external vision, as an
   arena's PX4 is), on their own UDP ports, true poses on Zenoh in the ``mocap/`` format and,
   for the camera source, the follower camera's rendered frames;
2. start one ``aaal ev-bridge`` per vehicle (its own process): it owns the vehicle's MAVLink
   link, feeds PX4 the mocap pose as external vision, sets the origin, and forwards the link to
   the app (follower) and to the carrier flight;
3. run ``aaal preflight``'s checklist against the follower (nothing armed; any FAIL ends the
   dry run), then the flight app (``FlightApp``): connect through the bridge, check that EV
   flows and PX4's position agrees with the mocap, origin and home, arm, take off;
4. once the follower is up, fly the carrier through MAVLink with ``aaal carrier``'s flight
   (``fly_carrier``): take off, move under the follower, wait;
5. the start gate: with mocap the carrier starts its trajectory (ω ramps up) and the landing
   starts once the carrier is at full speed; with the camera the follower first takes over in
   OFFBOARD over the standing pad, and only then does the carrier start: the follower tracks
   it from rest (the pad must stay in view while the carrier speeds up) but stays in
   synchronization (q = 0) until the carrier is at full speed: the approach gate. (Starting
   the carrier at the gate, as before, let it ramp for the ~1.4 s of the offboard pre-stream
   with nobody tracking: at 1.5 rad/s the pad was 0.54 m off and leaving the view when
   control began; docs/design-notes.md);
6. the follower lands; the carrier is told to land; bridges and stub stop; the report is
   written.

Only this module and the runner may import ``sim_stub`` (DESIGN.md); here it is the port helper
and the stub's own command line, run as a subprocess.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from aaal_flight.carrier.plan import CarrierFlightConfig
from aaal_flight.follower.app import FlightApp, FlightResult
from aaal_flight.follower.config import FlightConfig, load_flight_config
from aaal_flight.harness import machine_load
from aaal_flight.resources import shipped
from mocap.base.ports import free_tcp_port, free_udp_port
from mocap.scene.trajectory import Carrier, CarrierConfig
from sim_stub.vehicle_config import default_configs

DEFAULT_CONFIG = shipped("config", "dry_run")
# the stub world's carrier answers as this MAVLink system (the link takes no other)
CARRIER_SYSTEM_ID = default_configs(2)[1].system_id


class DryRunError(RuntimeError):
    """The dry run could not set its world up (stub, ports, config)."""


@dataclass(frozen=True)
class DryRunOptions:
    source: Literal["mocap", "camera"] = "mocap"
    estimator: str | None = None  # None: the config's
    compensator: str | None = None
    trajectory: Literal["circle", "figure_eight", "hover"] = "circle"
    omega_rad_s: float = 0.6
    radius_m: float = 1.0
    carrier_altitude_m: float = 1.0
    ramp_s: float = 3.0
    config: str = str(DEFAULT_CONFIG)
    overrides: tuple[str, ...] = ()
    log_dir: str = "logs"
    mocap_rate_hz: float = 120.0
    camera_rate_hz: float = 30.0
    # each frame reaches the app this long after its capture, as from a real camera and
    # driver (the benchmark's table 2 camera: 50 ms)
    camera_latency_s: float = 0.05
    settle_after_ramp_s: float = 1.0
    timeout_s: float = 150.0


@dataclass
class DryRunResult:
    flight: FlightResult
    carrier: dict = field(default_factory=dict)
    stub: dict = field(default_factory=dict)
    preflight: list = field(default_factory=list)  # aaal preflight's checks, before arming
    # the CPU the rest of the machine took beside the run (None: not measurable here)
    machine: machine_load.MachineLoad | None = None

    @property
    def loaded(self) -> bool:
        """Others took more of the machine than a real-time dry run can spare: its verdict
        says little about the app (machine_load; docs/testing.md)."""
        return self.machine is not None and self.machine.loaded

    def as_dict(self) -> dict:
        d = self.flight.as_dict()
        d["carrier"] = self.carrier
        d["stub"] = self.stub
        d["preflight"] = self.preflight
        d["machine"] = None if self.machine is None else self.machine.as_dict()
        d["machine_loaded"] = self.loaded
        return d


def _die_with_parent() -> None:
    """In the child, before exec: be killed when the parent dies (Linux PR_SET_PDEATHSIG), so a
    dry run killed with SIGKILL leaves no stub world running behind it."""
    try:
        import ctypes
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass  # not Linux: the --duration limit still ends it


PX4_ULOG = "px4_follower.ulg"  # the stub follower's ULog in the flight's log directory


def _keep_ulog(ulog_dir: str, log_dir: str) -> None:
    src = Path(ulog_dir) / "follower.ulg"
    if log_dir and src.exists() and Path(log_dir).is_dir():
        shutil.move(str(src), str(Path(log_dir) / PX4_ULOG))
    shutil.rmtree(ulog_dir, ignore_errors=True)


class StubProcess:
    """``python -m sim_stub run`` in a child process, stopped with SIGINT (then SIGKILL)."""

    def __init__(self, base_port: int, zenoh_port: int, mocap_rate_hz: float,
                 camera_rate_hz: float, max_duration_s: float = 600.0,
                 camera_latency_s: float = 0.0, gps: bool = True,
                 params: tuple[tuple[str, float], ...] = (), ulog_dir: str | None = None
                 ) -> None:
        # gps: an outdoor PX4 (--gps); False: the stub's default indoor PX4, which needs the
        # external vision an ev-bridge sends before it has any position
        self.args = [sys.executable, "-m", "sim_stub", "run", "--vehicles", "2",
                     *(["--gps"] if gps else []),
                     "--duration", f"{max_duration_s:g}",
                     "--base-port", str(base_port), "--zenoh", "peer",
                     "--zenoh-listen", str(zenoh_port), "--mocap-rate", f"{mocap_rate_hz:g}",
                     "--camera-rate", f"{camera_rate_hz:g}",
                     "--camera-latency-ms", f"{camera_latency_s * 1e3:g}", "--json",
                     *(["--ulog-dir", ulog_dir] if ulog_dir else []),
                     *(a for n, v in params for a in ("--param", f"{n}={v:g}"))]
        self.proc: subprocess.Popen | None = None
        self.info: dict = {}
        self.final: dict = {}

    async def start(self, timeout_s: float = 20.0) -> None:
        self.proc = subprocess.Popen(self.args, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     text=True, start_new_session=True,
                                     preexec_fn=_die_with_parent)
        line = await asyncio.wait_for(asyncio.to_thread(self.proc.stdout.readline), timeout_s)
        try:
            self.info = json.loads(line)["started"]
        except (json.JSONDecodeError, KeyError, TypeError):
            err = self.proc.stderr.read() if self.proc.poll() is not None else ""
            raise DryRunError(f"the stub world did not start: {line!r} {err[-2000:]}") from None

    async def stop(self) -> None:
        p = self.proc
        if p is None or p.poll() is not None:
            return
        with contextlib.suppress(ProcessLookupError):
            os.killpg(p.pid, signal.SIGINT)
        try:
            out, _ = await asyncio.wait_for(asyncio.to_thread(p.communicate), 10.0)
            for line in reversed((out or "").splitlines()):
                with contextlib.suppress(json.JSONDecodeError):
                    self.final = json.loads(line)
                    break
        except TimeoutError:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGKILL)
            await asyncio.to_thread(p.wait)


# The arena's PX4 parameters (docs/arena.md), as the stub's PX4s are configured: EKF2 fuses the
# external vision for position, height and yaw, no GPS; the EV delay is the mocap latency plus
# the bridge's sampling (5 ms + ~12 ms on average here).
ARENA_PX4_PARAMS = (("EKF2_EV_CTRL", 15), ("EKF2_HGT_REF", 3), ("EKF2_GPS_CTRL", 0),
                    ("EKF2_EV_DELAY", 15.0))


class BridgeProcess:
    """``aaal ev-bridge`` in a child process (``--json``), stopped with SIGINT."""

    def __init__(self, config: str, overrides: list[str], max_duration_s: float,
                 label: str = "follower") -> None:
        self.label = label
        self.args = [sys.executable, "-m", "aaal_flight", "ev-bridge", config, "--json",
                     "--duration", f"{max_duration_s:g}"]
        for o in overrides:
            self.args += ["--set", o]
        self.proc: subprocess.Popen | None = None
        self.final: dict = {}
        self._reader: asyncio.Future | None = None

    async def start(self, timeout_s: float = 40.0) -> None:
        self.proc = subprocess.Popen(self.args, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     text=True, start_new_session=True,
                                     preexec_fn=_die_with_parent)
        line = await asyncio.wait_for(asyncio.to_thread(self.proc.stdout.readline), timeout_s)
        if '"status"' not in line:
            err = self.proc.stderr.read() if self.proc.poll() is not None else ""
            raise DryRunError(f"the {self.label} ev-bridge did not start: {line!r} "
                              f"{err[-2000:]}")
        # keep reading its status lines so the pipe never fills
        self._reader = asyncio.ensure_future(asyncio.to_thread(self._drain))

    def _drain(self) -> None:
        assert self.proc is not None and self.proc.stdout is not None
        for line in self.proc.stdout:
            with contextlib.suppress(json.JSONDecodeError):
                d = json.loads(line)
                if "final" in d:
                    self.final = d["final"]

    async def stop(self) -> None:
        p = self.proc
        if p is None:
            return
        if p.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(p.pid, signal.SIGINT)
            try:
                await asyncio.wait_for(asyncio.to_thread(p.wait), 10.0)
            except TimeoutError:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(p.pid, signal.SIGKILL)
                await asyncio.to_thread(p.wait)
        if self._reader is not None:
            with contextlib.suppress(Exception):
                await asyncio.wait_for(self._reader, 5.0)


def bridge_overrides(body: str, px4_port: int, app_port: int, zenoh_port: int) -> list[str]:
    """The ev-bridge's config overrides for one stub vehicle: PX4's port, where to forward."""
    ep = f'["tcp/127.0.0.1:{zenoh_port}"]'
    return ["external_vision.enabled=true", f"external_vision.body={body}",
            f"external_vision.bridge.px4_url=udpin://127.0.0.1:{px4_port}",
            f'external_vision.bridge.forward_urls=["udpout://127.0.0.1:{app_port}"]',
            f"mocap.zenoh.connect={ep}"]


def carrier_config(opts: DryRunOptions) -> CarrierConfig:
    """The carrier's trajectory, placed so its start point lies under the follower's take-off
    column (the stub's follower starts at the origin): the camera sees the pad from the start."""
    r = opts.radius_m
    kind = "hover" if opts.trajectory == "hover" else opts.trajectory
    center_x = -r if kind == "circle" else 0.0
    return CarrierConfig(kind=kind, center_enu_m=(center_x, 0.0, opts.carrier_altitude_m),
                         radius_m=r, omega_rad_s=opts.omega_rad_s, ramp_s=opts.ramp_s)


def flight_config(opts: DryRunOptions, app_port: int, zenoh_port: int) -> FlightConfig:
    ep = f'["tcp/127.0.0.1:{zenoh_port}"]'
    ov = [f"vehicle.url=udpin://127.0.0.1:{app_port}", f"mocap.zenoh.connect={ep}",
          f"camera.zenoh.connect={ep}", f"source={opts.source}"]
    if opts.estimator:
        ov.append(f"controller.estimator.kind={opts.estimator}")
    if opts.compensator:
        ov.append(f"controller.compensator.kind={opts.compensator}")
    # SHC is given the carrier's angular rate, as in the thesis
    if opts.trajectory == "circle" and opts.omega_rad_s > 0:
        ov.append(f"controller.compensator.shc.omegas_rad_s=[{opts.omega_rad_s}]")
    if opts.source == "camera":
        ov += ["safety.watchdog.camera_required=true", "safety.watchdog.marker_required=true"]
    return load_flight_config(opts.config, ov + list(opts.overrides))


def carrier_flight_config(cfg: FlightConfig) -> CarrierFlightConfig:
    """The carrier flies in the follower's arena: one fence for both (the follower's
    ``safety.fence``). With the carrier's own default (a ±3 m box) the circle at 2 rad/s,
    whose centre is 1 m off the arena's, had its predicted stop leave the margin 2.5 s into
    the ramp: the carrier aborted into Hold and the pad braked under the landing follower."""
    return CarrierFlightConfig(fence=cfg.safety.fence)


def reason_with_carrier(reason: str, landed: bool, carrier_out: dict) -> str:
    """The flight's reason, with the carrier's abort when there was one: a carrier that aborted
    (Hold) moved the pad as no landing plan expects, and the follower's own reason (the pad
    lost, a late approach) is then only the consequence."""
    if landed or carrier_out.get("outcome") != "aborted":
        return reason
    return f"{reason} (after the carrier's flight aborted: {carrier_out.get('reason', '?')})"


def carrier_path(traj: CarrierConfig, n: int = 200) -> np.ndarray:
    c = Carrier(traj)
    period = 2 * math.pi / traj.omega_rad_s if traj.omega_rad_s > 0 else 1.0
    return np.array([c.sample(traj.ramp_s + period * k / n).p_enu_m for k in range(n)])


async def dry_run(opts: DryRunOptions, progress: Callable[[str], None] = lambda s: None
                  ) -> DryRunResult:
    from aaal_flight.carrier.flight import FlightSignals, fly_carrier
    from aaal_flight.edges.vehicle_link import VehicleLinkConfig

    meter = machine_load.start()
    base_port, zenoh_port = free_udp_port(), free_tcp_port()
    app_port, carrier_app_port = free_udp_port(), free_udp_port()
    traj = carrier_config(opts)
    cfg = flight_config(opts, app_port, zenoh_port)  # config errors before anything starts
    # the follower's own PX4 log (ULog), moved into the flight's log directory at the end
    ulog_dir = tempfile.mkdtemp(prefix="aaal-px4-ulog-")
    stub = StubProcess(base_port, zenoh_port, opts.mocap_rate_hz,
                       opts.camera_rate_hz if opts.source == "camera" else 0.0,
                       max_duration_s=opts.timeout_s + 120.0,
                       camera_latency_s=opts.camera_latency_s, gps=False,
                       params=ARENA_PX4_PARAMS, ulog_dir=ulog_dir)
    bridges = [BridgeProcess(opts.config, bridge_overrides(body, port, fwd, zenoh_port),
                             opts.timeout_s + 120.0, label=body)
               for body, port, fwd in (("follower", base_port, app_port),
                                       ("carrier", base_port + 1, carrier_app_port))]
    progress(f"starting the stub world (MAVLink {base_port}/{base_port + 1}, "
             f"Zenoh tcp/127.0.0.1:{zenoh_port}) and an ev-bridge per vehicle")
    signals = FlightSignals()
    events: dict[str, float] = {}

    def on_carrier_event(kind: str, text: str) -> None:
        events.setdefault(kind, time.monotonic())
        progress(f"carrier: {text}")

    carrier_task: asyncio.Task | None = None
    app: FlightApp | None = None

    async def start_carrier_when_follower_is_up() -> None:
        nonlocal carrier_task
        assert app is not None
        while app.link.telemetry.p_enu_m[2] < cfg.vehicle.takeoff_altitude_m - 0.3 \
                or not np.isfinite(app.link.telemetry.p_enu_m[2]):
            await asyncio.sleep(0.05)
        carrier_task = asyncio.create_task(fly_carrier(
            VehicleLinkConfig(url=f"udpin://127.0.0.1:{carrier_app_port}",
                              system_id=CARRIER_SYSTEM_ID), traj,
            carrier_flight_config(cfg), duration_s=opts.timeout_s, signals=signals,
            on_event=on_carrier_event), name="carrier-flight")

    async def gate() -> None:
        t0 = time.monotonic()
        while "ready" not in events:
            if carrier_task is not None and carrier_task.done():
                res = carrier_task.result()
                raise DryRunError(f"carrier flight ended early: {res.outcome}: {res.reason}")
            if time.monotonic() - t0 > 60.0:
                raise DryRunError("the carrier did not reach its start point within 60 s")
            await asyncio.sleep(0.05)
        if opts.source == "mocap":
            signals.start.set()
            events["start"] = time.monotonic()
            await asyncio.sleep(opts.ramp_s + opts.settle_after_ramp_s)
            progress("start gate open: landing")
        else:
            progress("start gate open: tracking; the carrier starts once OFFBOARD is on")

    async def start_carrier_when_tracking() -> None:
        """Camera: the carrier's trajectory starts when the follower's control loop runs."""
        assert app is not None
        while app.landing_start_s is None:
            await asyncio.sleep(0.01)
        signals.start.set()
        events["start"] = time.monotonic()
        events["tracking"] = app.landing_start_s
        progress("follower tracking: carrier started; approach once it is at speed")

    def approach_gate() -> bool:
        t = events.get("start")
        return t is not None and time.monotonic() - t >= opts.ramp_s + opts.settle_after_ramp_s

    app = FlightApp(cfg, log_dir=opts.log_dir, label=f"dry-run-{opts.source}",
                    carrier_path_enu_m=carrier_path(traj), start_gate=gate,
                    approach_gate=approach_gate if opts.source == "camera" else None)
    launcher: asyncio.Task | None = None
    starter: asyncio.Task | None = None
    carrier_out: dict = {}
    preflight: list = []
    try:
        await stub.start()
        for b in bridges:
            await b.start()
        # the arena's checklist (aaal preflight) on the follower, before anything arms
        from aaal_flight.follower.preflight_checks import run_checks
        checks = await run_checks(cfg)
        preflight = [dataclasses.asdict(c) for c in checks]
        failed = [c.line() for c in checks if not c.ok]
        progress(f"preflight: {len(checks) - len(failed)}/{len(checks)} checks pass")
        if failed:
            raise DryRunError("preflight failed: " + "; ".join(failed))
        launcher = asyncio.create_task(start_carrier_when_follower_is_up())
        if opts.source == "camera":
            starter = asyncio.create_task(start_carrier_when_tracking())
        progress("follower: connecting, checks, take-off")
        try:
            flight = await asyncio.wait_for(app.run(), opts.timeout_s)
        except TimeoutError:
            raise DryRunError(f"the flight did not end within {opts.timeout_s:g} s") from None
    finally:
        if launcher is not None:
            launcher.cancel()
        if starter is not None:
            starter.cancel()
        signals.land.set()
        if carrier_task is not None:
            try:
                res = await asyncio.wait_for(carrier_task, 40.0)
                carrier_out = res.to_json()
            except (TimeoutError, Exception) as exc:  # noqa: BLE001 - report, do not mask
                carrier_out = {"outcome": "unknown", "reason": repr(exc)}
        for b in bridges:
            await b.stop()
        await stub.stop()
        _keep_ulog(ulog_dir, app.result.log_dir)
    # The stub world has the last word on what physically happened: a landing the app
    # believes in but the stub saw as a crash (hard or off-pad touchdown) is no landing.
    for v in stub.final.get("vehicles", []):
        if v.get("name") == "follower" and v.get("crashed"):
            crash = [e for e in v.get("events", []) if e.get("kind") == "crash"]
            flight.landed = False
            flight.reason = ("the stub world reports a crash: "
                             + (crash[-1].get("detail", "") if crash else "?"))
    flight.reason = reason_with_carrier(flight.reason, flight.landed, carrier_out)
    return DryRunResult(flight=flight, carrier=carrier_out, stub=stub.final,
                        preflight=preflight,
                        machine=meter.stop() if meter is not None else None)
