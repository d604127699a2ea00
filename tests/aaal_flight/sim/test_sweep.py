"""The sweep's search: bisection to the tolerance, a lucky single success does not count; and
the sim/sweep/table commands end to end on short scenarios."""

import json
import threading
from pathlib import Path
from types import SimpleNamespace

import pytest

from aaal_flight.cli import main
from aaal_flight.sim.sweep import Evaluator, Trial, sweep
from aaal_flight.sim.tables import TABLES

QUICK = str(Path(__file__).resolve().parents[3] / "scenarios" / "quick.toml")


class ThresholdEvaluator(Evaluator):
    """Stands in for the simulator: lands below ``limit`` and at the ``lucky`` values."""

    def __init__(self, limit, lucky=()):
        super().__init__({}, "carrier.omega_rad_s", "<test>", None)
        self.limit, self.lucky, self.calls = limit, set(lucky), []

    def run(self, values):
        out = []
        for v in values:
            self.calls.append(v)
            ok = v <= self.limit or round(v, 9) in self.lucky
            out.append(Trial(v, ok, "landed" if ok else "timeout", 5.0 if ok else None))
            self.cache[round(v, 9)] = out[-1]
        return out


@pytest.mark.parametrize("limit", [0.37, 1.234, 2.9, 3.3])
def test_that_the_sweep_finds_the_limit_within_the_tolerance(limit):
    ev = ThresholdEvaluator(limit)
    res = sweep({}, "carrier.omega_rad_s", 0.2, 3.6, 0.05, evaluator=ev)
    assert limit - 0.05 <= res.best_value <= limit
    assert res.landing_time_s == 5.0


def test_that_a_lucky_success_without_its_neighbour_does_not_count():
    # 1.9 (the first midpoint) lands by luck, but 1.85 does not: the limit stays at 1.0
    ev = ThresholdEvaluator(1.0, lucky=[1.9])
    res = sweep({}, "carrier.omega_rad_s", 0.2, 3.6, 0.05, evaluator=ev)
    assert 0.95 <= res.best_value <= 1.0


def test_that_nothing_landing_and_everything_landing_are_reported():
    assert sweep({}, "x", 0.2, 3.6, 0.05, evaluator=ThresholdEvaluator(0.1)).best_value is None
    assert sweep({}, "x", 0.2, 3.6, 0.05, evaluator=ThresholdEvaluator(9.0)).best_value == 3.6


def test_that_the_tables_list_the_thesis_rows_first():
    assert [r.compensator for r in TABLES[1].rows] == ["po", "shc", "ahc"]
    thesis_rows = [r for r in TABLES[2].rows if r.thesis_max_omega_rad_s is not None]
    assert [(r.estimator, r.compensator) for r in thesis_rows] == [
        ("aise", "po"), ("kf", "po"), ("kf", "shc"), ("kf", "ahc")]
    assert TABLES[2].rows[:4] == tuple(thesis_rows)  # the thesis' rows first, in its order


def test_that_aaal_sim_prints_one_json_result(capsys):
    rc = main(["sim", QUICK, "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0 and out["landed"] is True
    for key in ("landing_time_s", "touchdown_error_m", "touchdown_vz_m_s", "max_tilt_deg",
                "reason"):
        assert key in out


def test_that_aaal_sim_writes_the_plots(tmp_path, capsys):
    assert main(["sim", QUICK, "--plot", str(tmp_path)]) == 0
    for name in ("logic_state.png", "top_view.png", "tracking_error.png"):
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_that_a_bad_override_exits_with_a_configuration_error(capsys):
    assert main(["sim", QUICK, "--set", "carrier.omega=1.0"]) == 2
    assert "carrier.omega" in capsys.readouterr().err


def test_that_aaal_sweep_runs_a_coarse_real_sweep(capsys):
    # ideal sensing, SHC: lands at 0.5 and at 1.5 rad/s (resolution 1.0: two rounds)
    rc = main(["sweep", QUICK, "--param", "carrier.omega_rad_s", "--lo", "0.5", "--hi", "1.5",
               "--tol", "0.5", "--json", "--jobs", "1"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0 and out["max_value"] == 1.5
    assert all(t["landed"] for t in out["trials"])


@pytest.mark.parametrize("cmd", ["sim", "sweep", "table"])
def test_that_every_command_has_help(cmd, capsys):
    with pytest.raises(SystemExit) as exc:
        main([cmd, "--help"])
    assert exc.value.code == 0 and "usage" in capsys.readouterr().out


class BatchRecorder(ThresholdEvaluator):
    """Records how many landings each round asks for at once."""

    def __init__(self, limit, workers):
        super().__init__(limit)
        self.executor = SimpleNamespace(workers=workers)  # only its worker count is read
        self.batches = []

    def run(self, values):
        values = list(values)
        self.batches.append(len(values))
        return super().run(values)


@pytest.mark.parametrize("workers", [4, 6, 8])
@pytest.mark.parametrize("limit", [0.37, 1.234, 2.9])
def test_that_n_workers_evaluate_n_landings_per_round_and_find_the_same_limit(workers, limit):
    two = BatchRecorder(limit, 2)
    many = BatchRecorder(limit, workers)
    res2 = sweep({}, "carrier.omega_rad_s", 0.2, 3.6, 0.05, evaluator=two)
    resn = sweep({}, "carrier.omega_rad_s", 0.2, 3.6, 0.05, evaluator=many)
    assert set(two.batches[1:]) == {2}  # one value and its neighbour per round
    assert max(many.batches[1:]) == workers  # workers / 2 values, each with its neighbour
    assert len(many.batches) < len(two.batches)
    assert limit - 0.05 <= resn.best_value <= limit
    assert abs(resn.best_value - res2.best_value) <= 0.05


def test_that_the_table_rows_run_at_once(monkeypatch, capsys):
    import aaal_flight.sim.sweep as sweep_mod
    from aaal_flight.sim.sweep import SweepResult

    n_rows = len(TABLES[1].rows)
    # every row's sweep waits for all the others: rows run one after another never get past
    barrier = threading.Barrier(n_rows, timeout=60)

    def fake_sweep(table, param, lo, hi, tol, **kw):
        barrier.wait()
        return SweepResult(param, lo, hi, tol, 1.0, 4.0)

    monkeypatch.setattr(sweep_mod, "sweep", fake_sweep)
    assert main(["table", "1", "--json", "--jobs", "1"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["max_omega_rad_s"] for r in rows] == [1.0] * n_rows


def test_that_the_envelope_names_each_rows_worst_corner(monkeypatch, capsys):
    import aaal_flight.sim.sweep as sweep_mod
    from aaal_flight.sim.sweep import SweepResult

    def fake_sweep(table, param, lo, hi, tol, **kw):
        # slower motors cost ω, the PO row the most
        slow = table.get("follower", {}).get("thrust_tau_s") == 0.08
        po = table["controller"]["compensator"]["kind"] == "po"
        best = 1.0 - (0.5 if slow and po else 0.2 if slow else 0.0)
        return SweepResult(param, lo, hi, tol, best, 4.0)

    monkeypatch.setattr(sweep_mod, "sweep", fake_sweep)
    assert main(["table", "1", "--envelope", "--json", "--jobs", "1"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["envelope_worst_corner"] for r in rows] == ["motor_80ms"] * len(rows)
    assert [r["envelope_worst_omega_rad_s"] for r in rows] == [0.5, 0.8, 0.8]
    assert all(set(r["envelope"]) >= {"nominal", "combined", "ekf_30ms"} for r in rows)
    # the closing speed at the max ω is a real landing's
    assert all(r["touchdown_vz_m_s"] is not None and r["touchdown_vz_m_s"] < 0 for r in rows)
