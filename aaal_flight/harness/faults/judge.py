"""A flown row judged: the first accepted action and its time from the injection, the
vehicle's end state and the flight log's completeness."""

from __future__ import annotations

import math
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from aaal_flight.harness.faults.catalogue import FaultSpec, RowResult
from aaal_flight.harness.faults.relay import VehicleView


def log_dir_of_row(row_dir: Path) -> str:
    """The row's flight log: the newest log directory the app wrote under ``row_dir``."""
    from aaal_flight.log.reader import FLIGHT
    dirs = sorted(p for p in row_dir.iterdir() if p.is_dir() and (p / FLIGHT).exists())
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


KILL_LOSS_S = 0.1  # what a SIGKILLed app's log may lack before the kill


def check_log(log_dir: str, killed: bool, t_kill_s: float | None = None) -> list[str]:
    """Problems with a flight log: messages unreadable, ticks not up to the end, no summary, a
    file cut short though the app ended by itself (a SIGKILLed app: everything up to the
    kill, the last chunk possibly cut)."""
    from aaal_flight.log.reader import FLIGHT, iter_messages
    problems: list[str] = []
    d = Path(log_dir)
    if not log_dir or not (d / FLIGHT).exists():
        return ["no flight log"]
    events: list[dict] = []
    ticks: list[float] = []
    stats: dict = {}
    for i, m in enumerate(iter_messages(d, ["/aaal/events", "/aaal/tick"], stats)):
        try:
            obj = m.json()
            if m.topic == "/aaal/tick":
                ticks.append(float(obj["t_s"]))
            else:
                events.append(obj)
        except (ValueError, KeyError, TypeError):
            problems.append(f"{m.topic} message {i} unreadable")
    if stats.get("cut") and not killed:
        problems.append(f"{FLIGHT} cut short ({stats['cut']}) though the app was not killed")
    kinds = [e.get("kind") for e in events]
    if killed:
        # a SIGKILL loses the writer's last flush period (50 ms, log/writer.py) and what the
        # loaded machine kept queued: KILL_LOSS_S from the kill is allowed, measured from the
        # last tick or, when the kill came right at offboard entry, from the offboard event
        t_offboard = next((float(e["t_s"]) for e in events if e.get("kind") == "offboard"),
                          None)
        last = ticks[-1] if ticks else t_offboard
        if t_kill_s is not None and last is not None and t_kill_s - last > KILL_LOSS_S:
            what = "last tick" if ticks else "offboard started, no ticks logged, and that"
            problems.append(f"{what} {t_kill_s - last:.3f} s before the kill")
    else:
        if not kinds or kinds[-1] != "summary":
            problems.append("no summary event at the end")
        # the shutdown's own events come after the last tick by design, and so do the retries
        # of a refused end-of-flight command (follower/terminal.py: on a dead link, land is
        # tried three times, seconds each)
        after_loop = ("summary", "shutdown_land", "terminal_refused", "terminal_escalated",
                      "terminal_failed")
        t_last = max((float(e["t_s"]) for e in events if e.get("kind") not in after_loop),
                     default=None)
        if ticks and t_last is not None and t_last - ticks[-1] > 0.1 and "offboard" in kinds:
            problems.append(f"ticks end {t_last - ticks[-1]:.2f} s before the last event")
    if "offboard" in kinds and not ticks and not (killed and t_kill_s is not None):
        problems.append("offboard started but no ticks logged")
    return problems


def stub_crashes(stub_final: dict) -> list[str]:
    """The follower's crashes as the stub world saw them (hard or off-pad touchdown): the stub
    has the last word on what physically happened, whatever the app believes."""
    out = []
    for v in stub_final.get("vehicles", []):
        if v.get("name") == "follower" and v.get("crashed"):
            out.append(f"stub: follower crashed ({v['crashed']})")
    return out


def judge(spec: FaultSpec, res: RowResult, view: VehicleView, t_inject: float | None,
           child_result: dict, killed: bool, stub_final: dict | None = None) -> None:
    from aaal_flight.log.writer import read_events
    events = read_events(res.log_dir) if res.log_dir else []
    res.problems += stub_crashes(stub_final or {})
    res.stub_dropped_s = float((stub_final or {}).get("dropped_s", 0.0) or 0.0)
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
        # PX4's reactions are timed on the stub's simulated clock: a stub that dropped time
        # (starved of CPU) reacts that much later on the wall clock, through no fault of the
        # app's; the time it dropped is allowed and the row says so
        late_s = res.stub_dropped_s if hit[1].startswith("px4:") else 0.0
        if hit[0] > spec.bound_s + late_s:
            res.problems.append(f"{hit[1]} after {hit[0]:.3f} s > bound {spec.bound_s:g} s"
                                + (f" + {late_s:.3f} s the stub dropped" if late_s else ""))
    for dt, o in after:
        if o in spec.avoid:
            res.problems.append(f"{o} at +{dt:.2f} s")
    if res.end_state not in spec.end_states:
        res.problems.append(f"vehicle ended {res.end_state}, expected one of {spec.end_states}")
    log_problems = check_log(res.log_dir, killed, t_inject if killed else None)
    res.log_complete = not log_problems
    res.problems += log_problems
    res.passed = not res.problems
