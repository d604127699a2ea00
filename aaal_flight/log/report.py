"""Thesis-style plots of a flight log (``aaal report LOG``): PNGs people look at instead of CSV.

* ``tracking_error.png`` — planar ‖e_p⊥‖ and vertical e_p3 over time (thesis fig. 6);
* ``logic_state.png`` — q over time (fig. 4);
* ``top_view.png`` — follower and pad paths from above, r_in / r_out circles at touchdown
  (fig. 5);
* ``commands.png`` — tilt and thrust: what the controller asked and what the supervisor let
  through;
* ``supervisor.png`` — the supervisor's action over time, with its triggers.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from aaal_flight.log import figures
from aaal_flight.log.writer import META, read_events, read_ticks

ACTIONS = ["NONE", "WARN", "LIMIT", "HOLD", "LAND", "KILL"]
SHAPING = {"TILT_LIMITED", "THRUST_LIMITED", "RATE_LIMITED"}


def _vec(cols: dict[str, np.ndarray], name: str) -> np.ndarray:
    return np.column_stack([cols[f"{name}_{a}"] for a in "xyz"])


def _tilt_deg(q: np.ndarray) -> np.ndarray:
    return np.degrees(np.arccos(np.clip(1 - 2 * (q[:, 1] ** 2 + q[:, 2] ** 2), -1, 1)))


def _logic_of(log_dir: str | Path) -> dict[str, float]:
    """The logic radii of the flight, from its meta.json (defaults if absent)."""
    try:
        meta = json.loads((Path(log_dir) / META).read_text())
        lg = meta["config"]["controller"]["logic"]
        r_m, d = float(lg["r_m_m"]), float(lg["delta_m"])
        return {"r_in_m": r_m - d / 2, "r_out_m": r_m + d / 2, "h_a_m": float(lg["h_a_m"])}
    except (OSError, KeyError, TypeError, ValueError):
        return {}


def write_report(log_dir: str | Path, out_dir: str | Path | None = None, *,
                 r_in_m: float | None = None, r_out_m: float | None = None,
                 h_a_m: float | None = None, ulog: str | Path | None = None) -> list[Path]:
    """Render the report of the flight in ``log_dir`` into ``out_dir`` (default: the log
    directory's ``report/``); with ``ulog`` (PX4's ``.ulg`` of the flight) also
    ``px4_overlay.png``. Returns the PNG paths."""
    plt = figures.pyplot()
    cols = read_ticks(log_dir)
    logic = _logic_of(log_dir)
    r_in_m = logic.get("r_in_m", 0.25) if r_in_m is None else r_in_m
    r_out_m = logic.get("r_out_m", 0.35) if r_out_m is None else r_out_m
    h_a_m = logic.get("h_a_m", 0.15) if h_a_m is None else h_a_m
    out = Path(out_dir) if out_dir is not None else Path(log_dir) / "report"
    out.mkdir(parents=True, exist_ok=True)
    t = cols["t_s"] - cols["t_s"][0]
    e_p = _vec(cols, "e_p")
    paths: list[Path] = []

    def save(fig, name: str) -> None:
        paths.append(figures.save(fig, out / name))

    title = Path(log_dir).name
    r_m = 0.5 * (r_in_m + r_out_m)
    paths += [
        figures.tracking_error(t, [("controller", e_p, "-")], r_m, h_a_m, title,
                               out / "tracking_error.png"),
        figures.logic_state(t, cols["q"], title, out / "logic_state.png"),
        figures.top_view(_vec(cols, "p_t"), _vec(cols, "p_f"), r_in_m, r_out_m, title,
                         out / "top_view.png"),
    ]

    q_cmd = np.column_stack([cols[f"cmd_q_{a}"] for a in "wxyz"])
    q_out = np.column_stack([cols[f"out_q_{a}"] for a in "wxyz"])
    fig, ax = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    ax[0].plot(t, _tilt_deg(q_cmd), label="controller", lw=0.8)
    ax[0].plot(t, _tilt_deg(q_out), label="sent", lw=0.8)
    ax[0].plot(t, cols["tilt_deg"], label="vehicle", lw=0.8)
    ax[0].set_ylabel("tilt [deg]")
    ax[0].legend(loc="upper right")
    ax[1].plot(t, cols["cmd_thrust"], label="controller", lw=0.8)
    ax[1].plot(t, cols["out_thrust"], label="sent", lw=0.8)
    ax[1].set_ylabel("thrust [norm]")
    ax[1].set_xlabel("t [s]")
    for a in ax:
        a.grid(True, alpha=0.3)
    ax[0].set_title("Commands")
    save(fig, "commands.png")

    level = np.array([ACTIONS.index(a) if a in ACTIONS else -1 for a in cols["action"]])
    fig, ax = plt.subplots(figsize=(8, 2.8))
    ax.step(t, level, where="post")
    ax.set_yticks(range(len(ACTIONS)), ACTIONS)
    t0 = cols["t_s"][0]
    for ev in read_events(log_dir):
        # label the triggers that decide something; the momentary shaping ones (a limit
        # touched for one tick) would bury them
        decisive = [r for r in ev.get("activated", []) if r not in SHAPING]
        if ev.get("kind") == "supervisor" and decisive:
            x = float(ev["t_s"]) - t0
            if 0 <= x <= t[-1]:
                ax.annotate(",".join(decisive), (x, ACTIONS.index(ev["action"])
                                                 if ev["action"] in ACTIONS else 0),
                            fontsize=7, rotation=20)
    ax.set_xlabel("t [s]")
    ax.set_title("Supervisor action")
    ax.grid(True, alpha=0.3)
    save(fig, "supervisor.png")
    if ulog is not None:
        from aaal_flight.log.ulog_overlay import overlay
        if not Path(ulog).exists():
            raise FileNotFoundError(f"{ulog}: no such ULog file")
        paths.append(overlay(log_dir, ulog, out)[0])
    return paths


def write_replay_figure(log_dir: str | Path, res, out_dir: str | Path | None = None) -> Path:
    """``replay.png``: the logged setpoints against the replayed ones (tilt, thrust, and the
    replayed logic state) — what another estimator or compensator would have commanded."""
    plt = figures.pyplot()
    out = Path(out_dir) if out_dir is not None else Path(log_dir) / "report"
    out.mkdir(parents=True, exist_ok=True)
    t = res.t_s - res.t_s[0]
    label = ", ".join(res.overrides) or "replay (same configuration)"
    fig, ax = plt.subplots(3, 1, figsize=(8, 6.5), sharex=True)
    ax[0].plot(t, _tilt_deg(res.logged[:, :4]), label="flown", lw=0.9)
    ax[0].plot(t, _tilt_deg(res.replayed[:, :4]), "--", label=label, lw=0.9)
    ax[0].set_ylabel("tilt sent [deg]")
    ax[0].legend(loc="upper right", fontsize=8)
    ax[1].plot(t, res.logged[:, 4], label="flown", lw=0.9)
    ax[1].plot(t, res.replayed[:, 4], "--", label=label, lw=0.9)
    ax[1].set_ylabel("thrust sent [norm]")
    ax[2].step(t, res.q_logic, where="post", label=label)
    ax[2].set_ylabel("q (replayed)")
    ax[2].set_xlabel("t [s]")
    for a in ax:
        a.grid(True, alpha=0.3)
    ax[0].set_title(f"{Path(log_dir).name}: flown vs replayed "
                    f"(max |Δ| {res.max_setpoint_diff:.3g})")
    return figures.save(fig, out / "replay.png")
