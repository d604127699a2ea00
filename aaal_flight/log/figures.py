"""The thesis-style figures, drawn from plain arrays: one implementation for the simulator's
``aaal sim --plot`` and the flight log's ``aaal report`` (matplotlib, Agg, PNG).

* :func:`logic_state` — q over time (thesis fig. 4);
* :func:`top_view` — pad and follower paths from above, r_in / r_out around the last pad
  position (fig. 5);
* :func:`tracking_error` — planar ‖e_p⊥‖ and vertical e_p3 over time (fig. 6).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from aaal_flight.resources import MissingExtra


def pyplot():
    """matplotlib.pyplot on the Agg backend (no display needed)."""
    try:
        import matplotlib
    except ImportError:
        # plotting is the optional extra aaal[plots]: a flight computer does not need it
        raise MissingExtra("plots", "matplotlib") from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    pyplot().close(fig)
    return path


def logic_state(t_s: np.ndarray, q: np.ndarray, title: str, path: Path) -> Path:
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(8, 2.6))
    ax.step(t_s, q, where="post")
    ax.set_yticks([0, 1, 2], ["0 sync", "1 approach", "2 landed"])
    ax.set_xlabel("t [s]")
    ax.set_title(f"Logic state — {title}")
    ax.grid(True, alpha=0.3)
    return save(fig, path)


def top_view(p_pad: np.ndarray, p_follower: np.ndarray, r_in_m: float, r_out_m: float,
             title: str, path: Path) -> Path:
    """Paths (N, 3) world ENU; the circles are drawn around the last finite pad position."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6, 6))
    ax.plot(p_pad[:, 0], p_pad[:, 1], label="pad", lw=1.0)
    ax.plot(p_follower[:, 0], p_follower[:, 1], label="follower", lw=1.0)
    ax.plot(p_follower[0, 0], p_follower[0, 1], "o", label="start")
    ok = np.isfinite(p_pad[:, 0])
    if ok.any():
        c = p_pad[ok][-1]
        ang = np.linspace(0.0, 2.0 * np.pi, 100)
        for r, name, style in ((r_in_m, "r_in", "g--"), (r_out_m, "r_out", "r--")):
            ax.plot(c[0] + r * np.cos(ang), c[1] + r * np.sin(ang), style, lw=0.8,
                    label=f"{name} = {r:.2f} m")
    ax.plot(p_follower[-1, 0], p_follower[-1, 1], "kx", label="end")
    ax.set_aspect("equal")
    ax.set_xlabel("x east [m]")
    ax.set_ylabel("y north [m]")
    ax.set_title(f"Top view — {title}")
    ax.legend(fontsize=8)
    ax.grid(True, alpha=0.3)
    return save(fig, path)


def tracking_error(t_s: np.ndarray, curves: Sequence[tuple[str, np.ndarray, str]],
                   r_m_m: float, h_a_m: float, title: str, path: Path) -> Path:
    """``curves``: (label, e_p (N, 3), line style) — e.g. the true error and the controller's."""
    plt = pyplot()
    fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    for label, e, style in curves:
        axes[0].plot(t_s, np.hypot(e[:, 0], e[:, 1]), style, label=f"‖e_p⊥‖ {label}")
        axes[1].plot(t_s, e[:, 2], style, label=f"e_p3 {label}")
    axes[0].axhline(r_m_m, color="grey", lw=0.8, ls="--", label="r_m")
    axes[1].axhline(h_a_m, color="grey", lw=0.8, ls="--", label="h_a")
    axes[0].set_ylabel("planar error [m]")
    axes[1].set_ylabel("vertical error [m]")
    axes[1].set_xlabel("t [s]")
    for ax in axes:
        ax.legend(fontsize=8)
        ax.grid(True, alpha=0.3)
    axes[0].set_title(f"Tracking error — {title}")
    return save(fig, path)
