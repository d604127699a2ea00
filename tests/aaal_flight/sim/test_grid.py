"""aaal grid: the product of params × seeds (× corners), tidy CSV + Parquet, the same rows on
local processes and on a Dask LocalCluster, a cell that kills its worker, Ctrl-C."""

import csv
import json
import os
import signal
import subprocess
import sys
import time
import types
from pathlib import Path

import dask
import pyarrow.parquet as pq
import pytest
from distributed import LocalCluster

from aaal_flight.cli import main
from aaal_flight.sim import grid
from aaal_flight.sim.executor import DaskExecutor, LocalExecutor
from mocap.base.tomlconf import read_toml
from tests.aaal_flight.sim.grid_cells import MARKERS_ENV, is_killer, killing_cell

ROOT = Path(__file__).resolve().parents[3]
QUICK = str(ROOT / "scenarios" / "quick.toml")
# mocap sensing: the seed draws the measurement noise, so rows differ from seed to seed
NOISY = ['sensing.kind="mocap"', 'controller.estimator.kind="kf"']


def quick_cells(seeds=(1, 2), omegas="0.5:1.0:0.5"):
    from mocap.base.tomlconf import apply_overrides
    table = apply_overrides(read_toml(QUICK), NOISY)
    return grid.make_cells(table, QUICK, [grid.parse_param(f"carrier.omega_rad_s={omegas}")],
                           seeds)


def comparable(rows):
    return [{k: v for k, v in r.items() if k not in grid.MACHINE_COLUMNS} for r in rows]


def test_that_params_and_seeds_are_parsed_with_both_ends_included():
    assert grid.parse_param("carrier.omega_rad_s=1.0:2.5:0.5").values == (1.0, 1.5, 2.0, 2.5)
    assert grid.parse_param("a.b=0.1:0.3:0.1").values == (0.1, 0.2, 0.3)
    assert grid.parse_param("seed=1:5:2").values == (1, 3, 5)
    assert grid.parse_param("controller.compensator.kind=shc,ahc").values == ("shc", "ahc")
    assert grid.parse_seeds("1-4") == (1, 2, 3, 4)
    assert grid.parse_seeds("3,7") == (3, 7)
    for bad in ("x", "x=", "x=2:1:0.5", "x=0:1:0", "x=a:b:c", "x=1:2"):
        with pytest.raises(ValueError, match="--param"):
            grid.parse_param(bad)
    with pytest.raises(ValueError, match="--seeds"):
        grid.parse_seeds("1-x")


def test_that_a_varied_key_wins_over_a_corner_and_the_seed_comes_last():
    cells = grid.make_cells({}, "<t>", [grid.parse_param("follower.thrust_tau_s=0.05")], (3,),
                            {"nominal": (), "slow": ("follower.thrust_tau_s=0.08",)})
    assert [c.corner for c in cells] == ["nominal", "slow"]
    assert cells[1].overrides() == ["follower.thrust_tau_s=0.08", "follower.thrust_tau_s=0.05",
                                    "seed=3"]


def test_that_aaal_grid_writes_the_tidy_table_and_the_summary(tmp_path, capsys):
    out = tmp_path / "g"
    rc = main(["grid", QUICK, *sum((["--set", s] for s in NOISY), []),
               "--param", "carrier.omega_rad_s=0.5:1.0:0.5", "--seeds", "1-2",
               "--out", str(out), "--json", "--jobs", "2"])
    summary = json.loads(capsys.readouterr().out)
    assert rc == 0 and summary["cells"] == summary["done"] == 4
    with (tmp_path / "g.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    table = pq.read_table(tmp_path / "g.parquet").to_pylist()
    assert [(r["carrier.omega_rad_s"], r["seed"]) for r in rows] == [
        ("0.5", "1"), ("0.5", "2"), ("1.0", "1"), ("1.0", "2")]
    assert [(r["carrier.omega_rad_s"], r["seed"]) for r in table] == [
        (0.5, 1), (0.5, 2), (1.0, 1), (1.0, 2)]
    sets = sum((["--set", s] for s in [*NOISY, "carrier.omega_rad_s=1.0"]), [])
    one = json.loads(subprocess.run(
        [sys.executable, "-m", "aaal_flight", "sim", QUICK, *sets, "--seed", "2", "--json"],
        capture_output=True, text=True, check=False, cwd=ROOT).stdout)
    for key in ("outcome", "landing_time_s", "touchdown_error_m", "max_tilt_deg"):
        assert table[3][key] == one[key]  # the figures of aaal sim --json, cell for cell
    assert [g["carrier.omega_rad_s"] for g in summary["groups"]] == [0.5, 1.0]
    for g in summary["groups"]:
        landed = [r for r in table if r["carrier.omega_rad_s"] == g["carrier.omega_rad_s"]
                  and r["landed"]]
        assert g["runs"] == 2 and g["landed"] == len(landed)


def test_that_a_bad_key_refuses_the_grid_before_any_landing(tmp_path, capsys):
    rc = main(["grid", QUICK, "--param", "carrier.omega=0.5:1.0:0.5", "--out",
               str(tmp_path / "g"), "--jobs", "1"])
    assert rc == 2 and "carrier.omega" in capsys.readouterr().err
    for twice in (["--param", "seed=1:3:1"], ["--param", "carrier.omega_rad_s=1.0"] * 2):
        assert main(["grid", QUICK, *twice, "--out", str(tmp_path / "g"), "--jobs", "1"]) == 2
        assert "--param" in capsys.readouterr().err


@pytest.fixture(scope="module")
def markers(tmp_path_factory):
    """Where killing cells leave a file per attempt; set before any worker starts."""
    path = tmp_path_factory.mktemp("markers")
    mp = pytest.MonkeyPatch()
    mp.setenv(MARKERS_ENV, str(path))
    yield path
    mp.undo()


@pytest.fixture(scope="module")
def cluster(markers):
    # "retried once": the scheduler reschedules a task whose worker died once, then fails it
    with dask.config.set({"distributed.scheduler.allowed-failures": 1}), LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
            dashboard_address=None) as c:
        yield c


def test_that_local_processes_and_a_dask_cluster_give_the_same_rows(cluster):
    cells = quick_cells(seeds=(1, 2, 3))
    with LocalExecutor(1) as ex:
        local = grid.run_grid(cells, ex)
    with DaskExecutor(cluster.scheduler_address) as ex:
        assert ex.workers == 2
        remote = grid.run_grid(cells, ex)
    assert not local.interrupted and not remote.interrupted
    assert len({r["touchdown_error_m"] for r in local.done}) > 1  # the seeds do matter
    for a, b in zip(comparable(local.rows), comparable(remote.rows), strict=True):
        assert a == b


def test_that_the_commands_take_the_cluster_by_its_address(cluster, tmp_path, capsys):
    sets = sum((["--set", s] for s in NOISY), [])
    for name, where in (("local", ["--jobs", "2"]),
                        ("dask", ["--scheduler", cluster.scheduler_address])):
        assert main(["grid", QUICK, *sets, "--param", "carrier.omega_rad_s=0.5,1.5",
                     "--seeds", "4-5", "--out", str(tmp_path / name), "--json", *where]) == 0
        assert json.loads(capsys.readouterr().out)["executor"].startswith(name)
    local, dask_rows = (comparable(pq.read_table(tmp_path / f"{n}.parquet").to_pylist())
                        for n in ("local", "dask"))
    assert local == dask_rows
    assert main(["sweep", QUICK, "--param", "carrier.omega_rad_s", "--lo", "0.5", "--hi", "1.5",
                 "--tol", "0.5", "--json", "--scheduler", cluster.scheduler_address]) == 0
    assert json.loads(capsys.readouterr().out)["max_value"] == 1.5


@pytest.mark.parametrize("backend", ["local", "dask"])
def test_that_a_cell_killing_its_worker_loses_only_that_cell(backend, cluster, markers):
    for old in markers.iterdir():
        old.unlink()
    cells = quick_cells(seeds=(1, 2, 3))
    ex = LocalExecutor(2) if backend == "local" else DaskExecutor(cluster.scheduler_address)
    with ex:
        run = grid.run_grid(cells, ex, cell_fn=killing_cell)
    with LocalExecutor(2) as ref_ex:
        ref = grid.run_grid([c for c in cells if not is_killer(c)], ref_ex)
    bad = [r for c, r in zip(cells, run.rows, strict=True) if is_killer(c)]
    good = [r for c, r in zip(cells, run.rows, strict=True) if not is_killer(c)]
    assert len(bad) == 1 and bad[0]["outcome"] == "error" and not bad[0]["landed"]
    assert "worker process died" in bad[0]["error"]
    assert comparable(good) == comparable(ref.rows)  # every other cell is intact
    assert len(list(markers.iterdir())) == 2  # it ran twice, then gave up


def test_that_ctrl_c_stops_the_grid_and_keeps_the_rows_done(tmp_path):
    out = tmp_path / "g"
    proc = subprocess.Popen(
        [sys.executable, "-m", "aaal_flight", "grid", QUICK, "--param",
         "carrier.omega_rad_s=0.5:2.0:0.1", "--seeds", "1-3", "--out", str(out), "--jobs", "1"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    csv_path = tmp_path / "g.csv"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        if csv_path.exists() and len(csv_path.read_text().splitlines()) >= 3:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    rows = list(csv.DictReader(csv_path.open()))
    table = pq.read_table(tmp_path / "g.parquet").to_pylist()
    assert 2 <= len(rows) == len(table) < 48
    assert all(r["outcome"] for r in rows)
    assert "interrupted" in stdout and "kept" in stderr
    assert os.path.getsize(csv_path) > 0


def test_that_aaal_grid_has_help(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["grid", "--help"])
    assert exc.value.code == 0 and "--scheduler" in capsys.readouterr().out


def test_that_the_envelope_adds_every_plant_corner_nominal_first(tmp_path, capsys):
    rc = main(["grid", QUICK, "--param", "carrier.omega_rad_s=1.0", "--envelope",
               "--out", str(tmp_path / "g"), "--json", "--jobs", "2"])
    summary = json.loads(capsys.readouterr().out)
    rows = pq.read_table(tmp_path / "g.parquet").to_pylist()
    names = list(summary["corners"])
    assert rc == 0 and names[0] == "nominal" and len(names) == len(set(names)) > 2
    assert [r["corner"] for r in rows] == names  # one seed: one row per corner, in order
    assert [g["corner"] for g in summary["groups"]] == names
    nominal = comparable(rows[:1])[0]
    assert any({**r, "corner": "nominal"} != nominal for r in comparable(rows[1:]))


def test_that_the_envelope_is_the_plant_modules_list_when_there_is_one(monkeypatch):
    fake = types.ModuleType("aaal_flight.sim.envelope")
    fake.corners = lambda scn: [("nominal", ()), ("slow", (f"physics_hz={scn.physics_hz * 2}",))]
    monkeypatch.setitem(sys.modules, "aaal_flight.sim.envelope", fake)
    assert grid.envelope_corners(read_toml(QUICK), QUICK) == {
        "nominal": (), "slow": ("physics_hz=1000.0",)}


def test_that_without_pyarrow_the_grid_writes_its_csv_and_says_why_no_parquet(
        tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "pyarrow", None)  # a flight computer: no cluster extra
    out = tmp_path / "g"
    rc = main(["grid", QUICK, "--param", "carrier.omega_rad_s=0.5", "--out", str(out),
               "--json", "--jobs", "1"])
    captured = capsys.readouterr()
    summary = json.loads(captured.out)
    assert rc == 0 and summary["parquet"] is None and summary["done"] == 1
    assert "pip install 'aaal[cluster]'" in captured.err
    assert (tmp_path / "g.csv").is_file() and not (tmp_path / "g.parquet").exists()
