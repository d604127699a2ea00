"""``aaal preflight CONFIG``: everything short of arming, as a checklist (PASS / FAIL, why).

Each check names what it found and what it wants. Nothing here arms, takes off or changes a
PX4 parameter: the app sets its failsafe parameters itself at the start of a flight and logs
the values it found (``params`` event, ``before``), which :func:`restore_params` writes back
(``aaal preflight --restore LOG``).

Checks: the link and the autopilot's identity; the PX4 parameters the flight relies on (EKF2
external vision, offboard loss, the RC-loss exception for offboard, hover thrust against the
controller's model, arming without GPS); the EV rate; PX4's local position against the mocap;
origin/home; the carrier body tracked; the fence containing both; the battery; the ground link;
PX4's own pre-arm checks.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import socket
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from aaal_flight.edges.vehicle_link import VehicleLink, VehicleLinkError, bounded
from aaal_flight.follower.config import FlightConfig

SAMPLE_S = 3.0  # how long the checklist watches telemetry and the mocap


@dataclass(frozen=True)
class CheckResult:
    name: str
    ok: bool
    found: str
    wanted: str
    reason: str = ""

    def line(self) -> str:
        why = f" — {self.reason}" if self.reason else ""
        return f"{'PASS' if self.ok else 'FAIL'}  {self.name:22s} found {self.found}; " \
               f"wanted {self.wanted}{why}"


def _param_checks(cfg: FlightConfig, p: dict[str, float]) -> list[CheckResult]:
    """The PX4 parameters the flight relies on, from what PX4 reported (``p``)."""
    out: list[CheckResult] = []
    ev = cfg.external_vision

    def val(name: str) -> float | None:
        return p.get(name)

    def add(name: str, ok: bool, wanted: str, reason: str = "") -> None:
        v = val(name)
        found = "no answer" if v is None else f"{v:g}"
        out.append(CheckResult(f"param {name}", v is not None and ok, found, wanted,
                               reason if v is not None else "PX4 did not answer for it"))

    if ev.enabled:
        ctrl = int(val("EKF2_EV_CTRL") or 0)
        add("EKF2_EV_CTRL", ctrl & 0b1011 == 0b1011, "bits 0,1,3 (15: position, height, "
            "velocity, yaw)", "EKF2 fuses only the EV parts set here")
        add("EKF2_HGT_REF", val("EKF2_HGT_REF") == 3, "3 (vision)",
            "the height must come from the mocap, the frame the app flies in")
        d = val("EKF2_EV_DELAY")
        add("EKF2_EV_DELAY", d is not None and 0 < d <= 100, "the mocap→PX4 lag, 1–100 ms",
            "0 treats every EV sample as current: a position error while moving")
        add("EKF2_GPS_CTRL", val("EKF2_GPS_CTRL") == 0, "0 indoors", "no GNSS in the arena")
        add("COM_ARM_WO_GPS", val("COM_ARM_WO_GPS") == 1, "1", "arming without GPS")
    want = cfg.vehicle.params
    for name, wanted in (("COM_OF_LOSS_T", want.com_of_loss_t_s),
                         ("COM_OBL_RC_ACT", float(want.com_obl_rc_act))):
        v = val(name)
        ok = v is not None and math.isclose(v, wanted, abs_tol=1e-3)
        add(name, True, f"{wanted:g}", "set by the app at its start (logged, --restore)"
            if not ok else "")
    rc_mode, exc = val("COM_RC_IN_MODE"), int(val("COM_RCL_EXCEPT") or 0)
    out.append(CheckResult(
        "RC-loss exception", rc_mode == 4 or bool(exc & 4),
        f"COM_RC_IN_MODE {rc_mode:g}, COM_RCL_EXCEPT {exc}" if rc_mode is not None else "no answer",
        "COM_RCL_EXCEPT bit 2 (offboard), or COM_RC_IN_MODE 4 (no RC)",
        "an RC loss must not take the vehicle out of offboard mid-landing"))
    hover, tol = val("MPC_THR_HOVER"), want.thr_hover_tolerance
    model = cfg.controller.vehicle.hover_thrust_norm
    out.append(CheckResult(
        "hover thrust", hover is not None and (tol <= 0 or abs(hover - model) <= tol),
        "no answer" if hover is None else f"MPC_THR_HOVER {hover:.3f}",
        f"controller.vehicle.hover_thrust_norm {model:.3f} ± {tol:g}",
        "the controller's thrust model must be PX4's"))
    return out


PARAMS = ("EKF2_EV_CTRL", "EKF2_HGT_REF", "EKF2_EV_DELAY", "EKF2_GPS_CTRL", "COM_ARM_WO_GPS",
          "COM_OF_LOSS_T", "COM_OBL_RC_ACT", "COM_RC_IN_MODE", "COM_RCL_EXCEPT",
          "MPC_THR_HOVER")


def _tcp_reachable(host: str, port: int, timeout_s: float = 2.0) -> str | None:
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            return None
    except OSError as exc:
        return str(exc)


async def run_checks(cfg: FlightConfig) -> list[CheckResult]:
    """The whole checklist against the vehicle and the mocap named in ``cfg``."""
    from mocap.streams.zenoh_io import checked_subscriber, open_session
    from safety.preflight import Check, PreflightInput, preflight
    out: list[CheckResult] = []
    link = VehicleLink(cfg.vehicle)
    session = sub = None
    try:
        try:
            await link.connect()
        except VehicleLinkError as exc:
            out.append(CheckResult("link", False, "no autopilot", f"PX4 on {cfg.vehicle.url}",
                                   str(exc)))
            return out + [CheckResult(n, False, "not checked", "-", "no link") for n in
                          ("parameters", "external vision", "position vs mocap", "home",
                           "PX4 pre-arm")]
        out.append(CheckResult("link", True, f"PX4 system {link._target_sys} on "
                               f"{cfg.vehicle.url}", "a PX4 autopilot"))
        bodies = [cfg.mocap.carrier_body]
        if cfg.external_vision.enabled:
            bodies.append(cfg.external_vision.body)
        try:
            session = await asyncio.to_thread(open_session, cfg.mocap.zenoh)
            sub = checked_subscriber(session, keys=cfg.mocap.zenoh.keys, bodies=bodies,
                                     cfg=cfg.mocap.plausibility)
        except Exception as exc:  # noqa: BLE001 - zenoh raises its own error types
            out.append(CheckResult("mocap", False, "no session", "Zenoh", str(exc)))
        await asyncio.sleep(SAMPLE_S)  # telemetry, EV and the mocap flow meanwhile
        params = await link.read_params(PARAMS)
        out += _param_checks(cfg, params)
        tel, now = link.telemetry, time.monotonic()
        ev = cfg.external_vision
        if ev.enabled:
            rate = tel.ev_rate_hz(now)
            out.append(CheckResult("external vision", rate >= ev.min_rate_hz,
                                   f"{rate:.1f} Hz of ODOMETRY on this link",
                                   f"≥ {ev.min_rate_hz:g} Hz", "" if rate >= ev.min_rate_hz
                                   else "is `aaal ev-bridge` running and routing this link?"))
        own = sub.latest(ev.body, now) if (sub is not None and ev.enabled) else None
        if ev.enabled:
            if own is None or not link.position_fresh():
                out.append(CheckResult("position vs mocap", False,
                                       "no PX4 position" if not link.position_fresh()
                                       else f"no mocap pose of {ev.body!r}",
                                       f"within {ev.agree_m * 100:g} cm, {ev.agree_yaw_deg:g}°"))
            else:
                from mocap.base.frames import yaw_of
                d = float(np.linalg.norm(tel.p_enu_m - np.asarray(own.msg.p_enu_m)))
                dyaw = abs((math.degrees(yaw_of(tel.q_wxyz) - yaw_of(np.asarray(own.msg.q_wxyz)))
                            + 180) % 360 - 180)
                ok = d <= ev.agree_m and dyaw <= ev.agree_yaw_deg
                out.append(CheckResult("position vs mocap", ok, f"{d * 100:.1f} cm, {dyaw:.1f}°",
                                       f"≤ {ev.agree_m * 100:g} cm, ≤ {ev.agree_yaw_deg:g}°"))
        out.append(CheckResult("home", tel.home_ok, "HOME_POSITION" if tel.home_ok else "none",
                               "a home (indoors: the origin set)",
                               "" if tel.home_ok else "the ev-bridge sets the origin once PX4 "
                               "has a local position"))
        carrier = sub.latest(cfg.mocap.carrier_body, now) if sub is not None else None
        tracked = carrier is not None and not carrier.msg.occluded and carrier.age_s < 0.2
        out.append(CheckResult("carrier tracked", tracked,
                               "no pose" if carrier is None else
                               f"age {carrier.age_s * 1000:.0f} ms"
                               + (", occluded" if carrier.msg.occluded else ""),
                               f"body {cfg.mocap.carrier_body!r}, fresh (< 200 ms)"))
        start = tel.p_enu_m if link.position_fresh() else (
            np.asarray(own.msg.p_enu_m) if own is not None else np.full(3, np.nan))
        path = (np.array([carrier.msg.p_enu_m]) if carrier is not None
                else np.full((1, 3), np.nan))
        fails = preflight(cfg.safety, PreflightInput(
            start_enu_m=start, carrier_path_enu_m=path, estimator_converged=True,
            link_ok=tel.connected, telemetry_age_s=0.0, battery_frac=tel.battery_frac))
        by = {f.check: f.explanation for f in fails}
        fence = [by[c] for c in (Check.START_IN_FENCE, Check.CARRIER_PATH_IN_FENCE) if c in by]
        out.append(CheckResult("fence contains both", not fence, "; ".join(fence) or "inside",
                               "follower and carrier inside the fence by its margin"))
        out.append(CheckResult("battery", Check.BATTERY not in by,
                               f"{tel.battery_frac * 100:.0f} %" if math.isfinite(
                                   tel.battery_frac) else "unknown",
                               f"≥ {cfg.safety.preflight.battery_min_frac:.0%}",
                               by.get(Check.BATTERY, "")))
        g = cfg.ground
        if g.enabled:
            err = await asyncio.to_thread(_tcp_reachable, g.host, g.port)
            out.append(CheckResult("ground link", err is None, f"{g.host}:{g.port} "
                                   + ("reachable" if err is None else "unreachable"),
                                   "the MQTT broker", err or ""))
        else:
            out.append(CheckResult("ground link", True, "disabled", "-",
                                   "[ground] enabled = false"))
        out.append(CheckResult("PX4 pre-arm", tel.armable,
                               "armable" if tel.armable else "not armable",
                               "SYS_STATUS PREARM_CHECK",
                               "" if tel.armable else (tel.status_texts[-1]
                                                       if tel.status_texts else "")))
        return out
    finally:
        if sub is not None:
            with contextlib.suppress(Exception):
                sub.close()
        if session is not None:
            with contextlib.suppress(Exception):
                session.close()
        await link.close()


async def restore_params(cfg: FlightConfig, log_dir: str | Path) -> dict[str, float]:
    """Write back the PX4 parameters a flight changed (its ``params`` event's ``before``)."""
    from mavsdk.asyncio.plugins.param import ParamAsync

    from aaal_flight.log.writer import read_events
    before: dict[str, float] = {}
    for e in read_events(log_dir):
        if e.get("kind") == "params" and isinstance(e.get("before"), dict):
            before = {str(k): float(v) for k, v in e["before"].items()}
    if not before:
        raise VehicleLinkError(f"{log_dir}: no 'params' event with the values before the "
                               "flight (was it flown by this version of the app?)")
    link = VehicleLink(cfg.vehicle)
    await link.connect()
    try:
        param = ParamAsync(link.system)
        t = cfg.vehicle.command_timeout_s
        for name, v in before.items():
            try:  # PX4 declares each parameter INT32 or FLOAT: set it as it is declared
                await bounded(param.get_param_int(name), t)
                is_int = True
            except Exception:  # noqa: BLE001 - MAVSDK's ParamError (wrong type) or a timeout
                is_int = False
            if is_int:
                await bounded(param.set_param_int(name, int(round(v))), t)
            else:
                await bounded(param.set_param_float(name, float(v)), t)
        return await link.read_params(tuple(before))
    finally:
        await link.close()


def as_json(results: list[CheckResult]) -> dict:
    return {"ok": all(r.ok for r in results), "checks": [asdict(r) for r in results]}
