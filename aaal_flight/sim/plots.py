"""PNG figures of one simulated landing, like the thesis' figures 4–6 (matplotlib, Agg).

* ``logic_state.png`` — the logic state q over time (fig. 4);
* ``top_view.png`` — follower and pad paths seen from above, with the r_in / r_out circles of
  the hysteresis around the pad at the landing (fig. 5);
* ``tracking_error.png`` — planar ‖e_p⊥‖ and vertical e_p3 tracking errors over time (fig. 6).
"""

from __future__ import annotations

from pathlib import Path

from aaal_flight.log import figures
from aaal_flight.sim.runner import SimResult
from aaal_flight.sim.scenario import ScenarioConfig


def write_plots(result: SimResult, scn: ScenarioConfig, out_dir: str | Path) -> list[Path]:
    """Write the three PNGs into ``out_dir`` (created); returns their paths."""
    if result.trace is None:
        raise ValueError("the result has no trace: run the landing with record=True")
    tr = result.trace.arrays()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t = tr["t_s"]
    title = f"{scn.name}: {result.outcome.name.lower()} at {result.end_time_s:.2f} s"
    logic = scn.controller.logic
    return [
        figures.logic_state(t, tr["q"], title, out / "logic_state.png"),
        figures.top_view(tr["p_carrier"], tr["p_follower"], logic.r_in_m, logic.r_out_m, title,
                         out / "top_view.png"),
        figures.tracking_error(t, [("true", tr["e_p_true"], "-"),
                                   ("controller", tr["e_p_est"], ":")],
                               logic.r_m_m, logic.h_a_m, title, out / "tracking_error.png"),
    ]
