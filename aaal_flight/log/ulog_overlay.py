"""PX4's own log (``.ulg``, read with pyulog) on the flight log's time base: ``px4_overlay.png``.

PX4 stamps its topics with its boot time (µs). The flight log's ``/px4/clock`` holds the offset
``local − boot`` that :class:`~aaal_flight.edges.vehicle_clock.VehicleClock` estimated during
the flight, so ``t_local = t_boot + offset`` puts every ULog sample on the app's clock (the
offset nearest in time is used: it moves only by a reboot or the crystals' drift).

Overlaid: the attitude setpoint PX4 got against its attitude (tilt, and what the app logged as
sent), the thrust setpoint against the app's, EKF2's position (``vehicle_local_position``, NED
→ ENU) against the mocap's pose of the follower (``/follower/mocap``,
:mod:`aaal_flight.log.own_pose`) — or, in a log without it (a camera flight without external
vision, a log from before it was kept), against the follower position the app used, which is
EKF2's own estimate as PX4 sent it, and labelled so — and PX4's mode, failsafe flag and log
messages.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from aaal_flight.log import figures
from aaal_flight.log.reader import iter_messages, read_ticks
from mocap.base.frames import ned_to_enu, quat_ned_frd_to_enu_flu

NAV_NAMES = {0: "MANUAL", 2: "POSCTL", 4: "HOLD", 5: "RTL", 12: "DESCEND", 14: "OFFBOARD",
             17: "TAKEOFF", 18: "LAND"}


def read_ulog(path: str | Path) -> dict[str, Any]:
    """The topics the overlay needs (``{topic: {field: array}}``) and the log messages."""
    from pyulog import ULog
    try:
        ulog = ULog(str(path), ["vehicle_attitude", "vehicle_attitude_setpoint",
                                "vehicle_local_position", "vehicle_status"])
    except Exception as exc:  # noqa: BLE001 - pyulog raises plain exceptions on bad files
        raise ValueError(f"{path}: not a readable ULog ({exc})") from None
    out: dict[str, Any] = {d.name: d.data for d in ulog.data_list}
    out["_messages"] = [(m.timestamp, m.log_level, m.message) for m in ulog.logged_messages]
    return out


def clock_offsets(log_dir: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """``(t_local_s, offset_s)`` of the flight's ``/px4/clock`` messages."""
    rows = [m.json() for m in iter_messages(log_dir, ["/px4/clock"])]
    if not rows:
        raise ValueError(f"{log_dir}: no /px4/clock in the flight log: cannot align a ULog "
                         "(a log from before the offset was logged?)")
    return (np.array([r["t_s"] for r in rows]), np.array([r["offset_s"] for r in rows]))


def follower_mocap(log_dir: str | Path) -> tuple[np.ndarray, np.ndarray] | None:
    """``(t_capture_s, p_enu_m (n, 3))`` of the follower's own mocap pose in the log, or None."""
    from aaal_flight.log.schemas import stamp_s
    from aaal_flight.log.writer import FOLLOWER_MOCAP_TOPIC
    t, p = [], []
    for m in iter_messages(log_dir, [FOLLOWER_MOCAP_TOPIC]):
        d = m.json()
        pos = d["pose"]["position"]
        t.append(stamp_s(d["timestamp"]))
        p.append([pos["x"], pos["y"], pos["z"]])
    if len(t) < 2:
        return None
    order = np.argsort(t, kind="stable")
    return np.array(t)[order], np.array(p, dtype=float)[order]


def to_local(t_boot_us: np.ndarray, clock: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """PX4 boot times (µs) on the app's clock (s), each with the offset nearest in time."""
    t_boot = np.asarray(t_boot_us, dtype=float) * 1e-6
    t_loc, off = clock
    guess = t_boot + off[0]
    idx = np.clip(np.searchsorted(t_loc, guess), 0, len(off) - 1)
    return t_boot + off[idx]


def _quats(d: dict[str, np.ndarray], name: str) -> np.ndarray:
    q = np.column_stack([d[f"{name}[{i}]"] for i in range(4)])
    return np.array([quat_ned_frd_to_enu_flu(x) for x in q])


def _tilt_deg(q: np.ndarray) -> np.ndarray:
    return np.degrees(np.arccos(np.clip(1 - 2 * (q[:, 1] ** 2 + q[:, 2] ** 2), -1, 1)))


def overlay(log_dir: str | Path, ulog_path: str | Path,
            out_dir: str | Path | None = None) -> tuple[Path, dict[str, float]]:
    """Write ``px4_overlay.png``; returns its path and ``{"position_rms_m": …,
    "position_reference": "mocap" | "telemetry"}``: the RMS of EKF2's position against the
    mocap's pose of the follower at its capture times when the log has it, else against the
    app's follower position at the ticks (then only a check of the alignment: both are EKF2's)."""
    plt = figures.pyplot()
    ul = read_ulog(ulog_path)
    clock = clock_offsets(log_dir)
    cols = read_ticks(log_dir)
    t0 = cols["t_s"][0]
    t = cols["t_s"] - t0
    out = Path(out_dir) if out_dir is not None else Path(log_dir) / "report"
    out.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(4, 1, figsize=(8, 9), sharex=True)
    stats: dict[str, float] = {}
    if "vehicle_attitude" in ul:
        att = ul["vehicle_attitude"]
        ax[0].plot(to_local(att["timestamp"], clock) - t0, _tilt_deg(_quats(att, "q")),
                   label="PX4 attitude", lw=0.8)
    if "vehicle_attitude_setpoint" in ul:
        sp = ul["vehicle_attitude_setpoint"]
        ts = to_local(sp["timestamp"], clock) - t0
        ax[0].plot(ts, _tilt_deg(_quats(sp, "q_d")), label="PX4 setpoint", lw=0.8)
        ax[1].plot(ts, -sp["thrust_body[2]"], label="PX4 setpoint", lw=0.8)
    q_out = np.column_stack([cols[f"out_q_{a}"] for a in "wxyz"])
    ax[0].plot(t, _tilt_deg(q_out), "--", label="app: sent", lw=0.8)
    ax[0].set_ylabel("tilt [deg]")
    ax[1].plot(t, cols["out_thrust"], "--", label="app: sent", lw=0.8)
    ax[1].set_ylabel("thrust [norm]")
    if "vehicle_local_position" in ul:
        lp = ul["vehicle_local_position"]
        tl = to_local(lp["timestamp"], clock) - t0
        p = np.array([ned_to_enu(np.array(v)) for v in zip(lp["x"], lp["y"], lp["z"],
                                                             strict=True)])
        mocap = follower_mocap(log_dir)
        if mocap is not None:
            t_ref, p_ref, ref = mocap[0] - t0, mocap[1], "mocap"
            label = "mocap"
        else:  # no mocap of the follower in this log: what the app got from PX4
            t_ref, ref = t, "telemetry"
            p_ref = np.column_stack([cols[f"p_f_{a}"] for a in "xyz"])
            label = "app (PX4 telemetry, no mocap)"
        for i, a in enumerate("xyz"):
            ax[2].plot(tl, p[:, i], label=f"EKF2 {a}", lw=0.8)
            ax[2].plot(t_ref, p_ref[:, i], "--", lw=0.8, label=f"{label} {a}")
        stats["position_reference"] = ref
        inside = (t_ref >= tl[0]) & (t_ref <= tl[-1]) & np.isfinite(p_ref).all(axis=1)
        if inside.any():
            err = np.column_stack([np.interp(t_ref[inside], tl, p[:, i]) - p_ref[inside, i]
                                   for i in range(3)])
            stats["position_rms_m"] = float(np.sqrt(np.mean(np.sum(err ** 2, axis=1))))
    ax[2].set_ylabel(f"position ENU [m]\n(EKF2 vs {stats.get('position_reference', '-')})")
    if "vehicle_status" in ul:
        st = ul["vehicle_status"]
        ts = to_local(st["timestamp"], clock) - t0
        ax[3].step(ts, st["nav_state"], where="post", label="nav_state")
        fs = st["failsafe"].astype(bool)
        if fs.any():
            ax[3].plot(ts[fs], st["nav_state"][fs], "rx", label="failsafe")
        ticks = sorted(set(int(x) for x in st["nav_state"]))
        ax[3].set_yticks(ticks, [NAV_NAMES.get(k, str(k)) for k in ticks])
    for t_us, _level, text in ul["_messages"]:
        x = float(to_local(np.array([t_us]), clock)[0] - t0)
        if t[0] - 5 <= x <= t[-1] + 5:
            ax[3].axvline(x, color="0.7", lw=0.5)
            ax[3].annotate(text[:28], (x, ax[3].get_ylim()[1]), fontsize=6, rotation=90,
                           va="top")
    ax[3].set_xlabel("t [s] (flight log clock)")
    for a in ax:
        a.grid(True, alpha=0.3)
        a.legend(loc="upper right", fontsize=6, ncol=3)
    ax[0].set_title(f"{Path(log_dir).name}: PX4's log ({Path(ulog_path).name}) overlaid")
    return figures.save(fig, out / "px4_overlay.png"), stats
