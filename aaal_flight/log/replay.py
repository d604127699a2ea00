"""``aaal replay``: a logged flight fed through the same closed-loop tick, offline.

The flight app calls :class:`~aaal_flight.loop.tick.ClosedLoop` in two ways: ``measure`` as each
carrier measurement arrives (between ticks) and ``step`` once per control tick. Both calls are
logged with everything they were given — ``/aaal/measurement`` (the measurement and the time it
was handed over) and ``/aaal/tick_input`` (the whole :class:`~aaal_flight.loop.messages.TickInput`
and the setpoint the tick returned) — in the order they were made: the log's writer keeps one
queue, so file order is call order. Replaying them in that order into a fresh ``ClosedLoop``
built from the flight's own configuration (``meta.json``) reproduces every setpoint to the last
bit (floats travel as JSON's shortest round-trip repr; NaN/inf as text). With ``--set`` the
loop is built from a changed configuration — another estimator or compensator — and shows what
it would have commanded on the same inputs. The follower's logged path is what it flew: the
replay is open loop (the vehicle did not fly the new commands).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from aaal_flight.core.types import FollowerState, TargetMeasurement
from aaal_flight.log.writer import CAMERA_TOPIC, DETECTION_TOPIC
from aaal_flight.loop.messages import LinkStatus, SourceStatus, TickInput, TickOutput

MEASUREMENT_TOPIC = "/aaal/measurement"
TICK_INPUT_TOPIC = "/aaal/tick_input"
# the hover pre-stream before offboard, through the supervisor (ClosedLoop.prestream): the
# first supervised tick is rate-limited from the last one, so the replay primes it too
PRESTREAM_TOPIC = "/aaal/prestream"


def encode_prestream(t_s: float, q_wxyz: Any, thrust_norm: float) -> dict[str, Any]:
    return {"t_s": _f(t_s), "q_wxyz": _vec(q_wxyz), "thrust_norm": _f(thrust_norm)}


def _f(x: float | None) -> float | str | None:
    """A float exactly as JSON can carry it (non-finite as text)."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else str(x)


def _uf(x: Any) -> float | None:
    return None if x is None else float(x)


def _vec(v: Any) -> list | None:
    return None if v is None else [_f(x) for x in np.asarray(v, dtype=float).tolist()]


def _uvec(v: Any) -> np.ndarray | None:
    return None if v is None else np.array([float(x) for x in v])


def encode_measurement(meas: TargetMeasurement, t_now_s: float | None) -> dict[str, Any]:
    return {"t_now_s": _f(t_now_s), "t_meas_s": _f(meas.t_meas_s),
            "p_enu_m": _vec(meas.p_enu_m), "v_enu_m_s": _vec(meas.v_enu_m_s)}


def decode_measurement(d: dict[str, Any]) -> tuple[TargetMeasurement, float | None]:
    return (TargetMeasurement(t_meas_s=float(d["t_meas_s"]), p_enu_m=_uvec(d["p_enu_m"]),
                              v_enu_m_s=_uvec(d.get("v_enu_m_s"))), _uf(d.get("t_now_s")))


def encode_tick(inp: TickInput, res: TickOutput) -> dict[str, Any]:
    """The tick's input and the setpoint it returned (``None``: LAND/KILL, nothing sent)."""
    f, s, lk = inp.follower, inp.source, inp.link
    sp = res.setpoint
    return {
        "t_s": _f(inp.t_s),
        "follower": {"t_s": _f(f.t_s), "p_enu_m": _vec(f.p_enu_m),
                     "v_enu_m_s": _vec(f.v_enu_m_s), "q_wxyz": _vec(f.q_wxyz)},
        "source": {"t_pose_s": _f(s.t_pose_s), "t_camera_s": _f(s.t_camera_s),
                   "t_marker_s": _f(s.t_marker_s)},
        "link": {"t_telemetry_s": _f(lk.t_telemetry_s), "armed": bool(lk.armed),
                 "connected": bool(lk.connected), "ground_link_ok": bool(lk.ground_link_ok),
                 "battery_frac": _f(lk.battery_frac), "in_air": bool(lk.in_air),
                 "t_attitude_s": _f(lk.t_attitude_s), "t_heartbeat_s": _f(lk.t_heartbeat_s),
                 "t_flight_mode_s": _f(lk.t_flight_mode_s),
                 "telemetry_tasks_ok": bool(lk.telemetry_tasks_ok)},
        "measurements": [encode_measurement(m, None) for m in inp.measurements],
        "operator_commands": list(inp.operator_commands),
        "approach_allowed": bool(inp.approach_allowed),
        "t_landing_start_s": _f(inp.t_landing_start_s), "signal_abort": bool(inp.signal_abort),
        "own_mocap": None if inp.own_mocap is None else {"t_s": _f(inp.own_mocap[0]),
                                                         "q_wxyz": _vec(inp.own_mocap[1])},
        "setpoint": None if sp is None else {"t_s": _f(sp.t_s), "q_wxyz": _vec(sp.q_wxyz),
                                             "thrust_norm": _f(sp.thrust_norm)},
        "action": res.action.name,
    }


def decode_tick(d: dict[str, Any]) -> TickInput:
    f, s, lk = d["follower"], d["source"], d["link"]
    return TickInput(
        t_s=float(d["t_s"]),
        follower=FollowerState(float(f["t_s"]), _uvec(f["p_enu_m"]), _uvec(f["v_enu_m_s"]),
                               _uvec(f["q_wxyz"])),
        source=SourceStatus(t_pose_s=_uf(s["t_pose_s"]), t_camera_s=_uf(s["t_camera_s"]),
                            t_marker_s=_uf(s["t_marker_s"])),
        link=LinkStatus(t_telemetry_s=_uf(lk["t_telemetry_s"]), armed=lk["armed"],
                        connected=lk["connected"], ground_link_ok=lk["ground_link_ok"],
                        battery_frac=float(lk["battery_frac"]), in_air=lk.get("in_air", True),
                        # logs from before these were watched on their own: as fresh as the
                        # position (what the supervisor then saw)
                        t_attitude_s=_uf(lk.get("t_attitude_s", lk["t_telemetry_s"])),
                        t_heartbeat_s=_uf(lk.get("t_heartbeat_s", d["t_s"])),
                        t_flight_mode_s=_uf(lk.get("t_flight_mode_s", d["t_s"])),
                        telemetry_tasks_ok=lk.get("telemetry_tasks_ok", True)),
        measurements=tuple(decode_measurement(m)[0] for m in d["measurements"]),
        operator_commands=tuple(d["operator_commands"]),
        approach_allowed=d["approach_allowed"], t_landing_start_s=_uf(d["t_landing_start_s"]),
        signal_abort=d["signal_abort"],
        own_mocap=None if d.get("own_mocap") is None else (float(d["own_mocap"]["t_s"]),
                                                           _uvec(d["own_mocap"]["q_wxyz"])))


def _setpoint_vec(sp: dict[str, Any] | None) -> np.ndarray:
    """q (4) and thrust as one vector; no setpoint (LAND/KILL) as NaNs."""
    if sp is None:
        return np.full(5, np.nan)
    return np.array([float(x) for x in sp["q_wxyz"]] + [float(sp["thrust_norm"])])


@dataclass
class ReplayResult:
    ticks: int = 0
    measurements: int = 0
    overrides: list[str] = field(default_factory=list)
    max_setpoint_diff: float = 0.0  # largest |replayed − logged| over q and thrust
    setpoints_missing: int = 0  # ticks where one side sent a setpoint and the other did not
    redetected: int = 0  # camera measurements detected again (--set camera.…)
    # the exact re-detection (logs with /camera/detection): frames the log lacks (the flight's
    # own detection kept) and frames re-detected from JPEG (not the flight's pixels)
    redetect_missing: int = 0
    redetect_lossy: int = 0
    redetect_mode: str = ""  # "exact" (the flight's frames and inputs), "approximate", ""
    t_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    logged: np.ndarray = field(default_factory=lambda: np.zeros((0, 5)))  # q_wxyz, thrust
    replayed: np.ndarray = field(default_factory=lambda: np.zeros((0, 5)))
    q_logic: np.ndarray = field(default_factory=lambda: np.zeros(0))  # replayed logic state

    def as_dict(self) -> dict[str, Any]:
        return {"ticks": self.ticks, "measurements": self.measurements,
                "overrides": self.overrides, "max_setpoint_diff": self.max_setpoint_diff,
                "redetected": self.redetected, "redetect_mode": self.redetect_mode,
                "redetect_missing": self.redetect_missing,
                "redetect_lossy": self.redetect_lossy,
                "setpoints_missing": self.setpoints_missing}


# What the closed loop (and the re-detection) is built from. The rest of a logged configuration
# (vehicle link, external vision, ground link, mocap networking, log) never reaches it, and a
# newer app's checks on those sections (e.g. the wildcard-listener refusal of issue 18) must not
# refuse to replay a flight logged before them: they take their defaults here.
LOOP_SECTIONS = ("source", "controller", "safety", "landing", "camera")


def build_loop(meta: dict[str, Any], overrides: list[str], source: str):
    """The flight's ``ClosedLoop`` from its logged configuration (:data:`LOOP_SECTIONS`), with
    ``--set`` overrides, and that configuration."""
    from aaal_flight.follower.config import FlightConfig
    from aaal_flight.loop.build import make_controller
    from aaal_flight.loop.tick import ClosedLoop
    from mocap.base.tomlconf import apply_overrides, build
    from safety.supervisor import Supervisor
    logged = {k: v for k, v in meta.get("config", {}).items() if k in LOOP_SECTIONS}
    cfg = build(FlightConfig, apply_overrides(logged, overrides), source=source)
    return ClosedLoop(make_controller(cfg.controller), Supervisor(cfg.safety),
                      touchdown_thrust_frac=cfg.landing.touchdown_thrust_frac), cfg


def replay(log: str | Path, overrides: list[str] | None = None,
           progress: bool = False) -> ReplayResult:
    """Replay the flight in ``log`` (a directory) through a fresh closed loop."""
    from tqdm import tqdm

    from aaal_flight.log.reader import iter_messages, read_meta
    overrides = list(overrides or [])
    meta = read_meta(log)
    if "config" not in meta:
        raise ValueError(f"{log}: no flight configuration in meta.json (not a flight log?)")
    loop, cfg = build_loop(meta, overrides, f"{Path(log) / 'meta.json'} + --set")
    res = ReplayResult(overrides=overrides)
    t, logged, replayed, q = [], [], [], []
    exact = _exact_redetector(log, cfg, overrides)
    fresh, t_first_tick = ([], None) if exact is not None else _redetected(log, cfg, overrides)
    res.redetected = len(fresh)
    res.redetect_mode = "exact" if exact is not None else "approximate" if fresh else ""
    # the flight's camera measurements to stand in for: capture time → the re-detection
    pending: dict[float, TargetMeasurement | None] = {}
    k_fresh = 0
    topics = [MEASUREMENT_TOPIC, TICK_INPUT_TOPIC, PRESTREAM_TOPIC]
    if exact is not None:
        topics += [CAMERA_TOPIC, DETECTION_TOPIC]
    msgs = iter_messages(log, topics)
    for m in tqdm(msgs, desc="replay", unit="msg", disable=not progress, leave=False):
        d = m.json()
        if m.topic == PRESTREAM_TOPIC:
            loop.prestream(float(d["t_s"]), _uvec(d["q_wxyz"]), float(d["thrust_norm"]))
            continue
        if m.topic == CAMERA_TOPIC:
            exact.frame(d)
            continue
        if m.topic == DETECTION_TOPIC:
            _redetect_one(exact, d, pending, loop, res)
            continue
        if m.topic == MEASUREMENT_TOPIC:
            meas, t_now = decode_measurement(d)
            if meas.t_meas_s in pending:  # the flight's detection of a re-detected frame
                meas = pending.pop(meas.t_meas_s)
                if meas is None:
                    continue  # the changed detector did not find the pad there
                res.redetected += 1
            elif t_first_tick is not None and meas.t_meas_s >= t_first_tick:
                continue  # re-detected instead (below)
            loop.measure(meas, t_now_s=t_now)
            res.measurements += 1
            continue
        inp = decode_tick(d)
        while k_fresh < len(fresh) and fresh[k_fresh].t_now_s <= inp.t_s:
            loop.measure(fresh[k_fresh].meas, t_now_s=fresh[k_fresh].t_now_s)
            res.measurements += 1
            k_fresh += 1
        out = loop.step(inp)
        sp = out.setpoint
        mine = _setpoint_vec(None if sp is None else
                             {"q_wxyz": sp.q_wxyz, "thrust_norm": sp.thrust_norm})
        theirs = _setpoint_vec(d.get("setpoint"))
        t.append(float(d["t_s"]))
        logged.append(theirs)
        replayed.append(mine)
        q.append(out.record.q)
        res.ticks += 1
    if not t:
        raise ValueError(f"{log}: no {TICK_INPUT_TOPIC} messages (a log from before replay?)")
    if exact is not None:
        res.redetect_missing, res.redetect_lossy = exact.missing + exact.refused, exact.lossy
    res.t_s, res.logged, res.replayed = np.array(t), np.array(logged), np.array(replayed)
    res.q_logic = np.array(q, dtype=float)
    both = ~np.isnan(res.logged[:, 0]) & ~np.isnan(res.replayed[:, 0])
    res.setpoints_missing = int(np.sum(np.isnan(res.logged[:, 0]) != np.isnan(res.replayed[:, 0])))
    if both.any():
        res.max_setpoint_diff = float(np.max(np.abs(res.replayed[both] - res.logged[both])))
    return res


def _exact_redetector(log: str | Path, cfg, overrides: list[str]):
    """A :class:`~aaal_flight.log.redetect.Redetector` when ``--set camera.…`` changes a camera
    flight whose log has ``/camera/detection`` (the first comes with the first processed
    frame, early in the file), else None."""
    from aaal_flight.log.reader import iter_messages
    from aaal_flight.log.redetect import Redetector, wants_redetect
    if not wants_redetect(overrides) or cfg.source != "camera":
        return None
    if next(iter(iter_messages(log, [DETECTION_TOPIC])), None) is None:
        return None
    return Redetector(cfg.camera)


def _redetect_one(exact, d: dict[str, Any], pending: dict, loop, res: ReplayResult) -> None:
    """One ``/camera/detection`` record: its frame through the changed detector. A frame the
    flight made a measurement of waits for that measurement's message (same hand-over);
    one found only now is handed over when the flight finished the frame."""
    status, meas = exact.record(d)
    if status == "missing":
        return  # the frame is not in the log: the flight's own detection stays
    if d.get("detected") and d.get("state") is not None:
        pending[meas.t_meas_s if meas is not None else float(d["t_capture_s"])] = meas
    elif meas is not None:
        loop.measure(meas, t_now_s=float(d.get("t_done_s", meas.t_meas_s)))
        res.measurements += 1
        res.redetected += 1


def _redetected(log: str | Path, cfg, overrides: list[str]):
    """With ``--set camera.…`` on a camera flight: the frames from the first tick on detected
    again (:mod:`aaal_flight.log.redetect`; the detections before it, which made the estimator
    converge before offboard, stay the flight's own: no follower state is logged for them).
    Returns ``(re-detected, t_first_tick)``, or ``([], None)``."""
    from aaal_flight.log.reader import iter_messages
    from aaal_flight.log.redetect import redetect, wants_redetect
    if not wants_redetect(overrides) or cfg.source != "camera":
        return [], None
    frames, ticks, delays = [], [], []
    for m in iter_messages(log, ["/camera/image", TICK_INPUT_TOPIC, MEASUREMENT_TOPIC]):
        d = m.json()
        if m.topic == "/camera/image":
            frames.append(d)
        elif m.topic == TICK_INPUT_TOPIC:
            ticks.append(decode_tick(d).follower)
        else:
            meas, t_now = decode_measurement(d)
            if t_now is not None:
                delays.append(t_now - meas.t_meas_s)
    if not ticks or not frames:
        return [], None
    t0 = ticks[0].t_s
    frames = [f for f in frames
              if f["timestamp"]["sec"] + f["timestamp"]["nsec"] * 1e-9 >= t0]
    delay = float(np.median(delays)) if delays else 0.0
    return redetect(frames, ticks, cfg.camera, delay), t0
