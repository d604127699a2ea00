"""Mutation testing as a figure: how many one-line breakages of the laws the tests catch.

Runs mutmut (the ``mutation`` extra) over ``aaal_flight/core``, ``aaal_flight/estimation`` and
``safety/``, each against its own tests (``tests/`` mirrors the source), and prints killed /
survived per module; ``--json`` prints a list of objects with ``module``, ``killed``,
``survived`` (and ``other``: mutants mutmut could not decide, e.g. suspicious). mutmut runs
for each mutant only the selected tests that executed the mutated function, fastest first,
stopping at the first failure. The tests run under the ``mutation`` hypothesis profile
(tests/conftest.py: the large example counts capped at 50), and the few slow end-to-end tests
listed in :data:`TARGETS` are left out. Each package is mutated in a copy of the tree in a
temporary folder, so the working tree is never touched.

CPU-heavy (tens of minutes on two cores): run it on purpose, in the background, and quote
it (docs/testing.md lists the survivors). ``--survivors FILE`` writes every surviving
mutant's diff there. Each module is its own mutmut run; ``--record FILE`` merges each
module's row into a JSON file as soon as it is done (with the commit it ran on), and
``--resume`` skips the modules already recorded there, so a long run can be stopped and
taken up again, or made one module at a time.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("aaal_flight", "mocap", "safety", "sim_stub")
COPIED = (*PACKAGES, "tests", "docs", "config", "configs", "scenarios", "pyproject.toml")


@dataclass(frozen=True)
class Target:
    """One package: its tests, and the slow ones left out of the per-mutant runs."""

    package: str  # as a path, e.g. "aaal_flight/core"
    tests: tuple[str, ...]
    deselect: tuple[str, ...] = field(default=())


TARGETS = (
    Target("aaal_flight/core", ("tests/aaal_flight/core",), (
        # renders camera frames and flies the acquisition (3–4 s each): vision, not the laws
        "tests/aaal_flight/core/test_visibility.py::"
        "test_that_with_the_rendered_camera_the_acquisition_lands_where_the_plain_catch_up_fails",
        # 60 s AHC loops repeated over random bands, loop gains and two steps (2–7 s each): the
        # grid, constant, saturation and parametrisation tests stay
        "tests/aaal_flight/core/test_ahc.py::"
        "test_that_an_unknown_frequency_anywhere_in_the_band_is_learned",
        "tests/aaal_flight/core/test_ahc.py::"
        "test_that_a_controller_gain_other_than_the_modelled_one_still_converges",
        "tests/aaal_flight/core/test_ahc.py::"
        "test_that_the_frequency_estimate_error_is_the_sampling_s_first_order_bias",
    )),
    Target("aaal_flight/estimation", ("tests/aaal_flight/estimation",)),
    Target("safety", ("tests/safety",), (
        # runs a subprocess per module to check its imports; mutants do not change imports
        "tests/safety/test_imports.py",
    )),
)

# Per module, the unit tests that state its contract (fast: mutmut runs them once for its
# statistics and then, per mutant, those that executed the mutated code). A module not named
# here is run against its package's whole selection.
_C, _E, _S = "tests/aaal_flight/core/", "tests/aaal_flight/estimation/", "tests/safety/"
MODULE_TESTS = {
    "aaal_flight/core/anti_windup.py": (f"{_C}test_anti_windup.py", f"{_C}test_shc.py",
                                        f"{_C}test_ahc.py"),
    "aaal_flight/core/shc.py": (f"{_C}test_shc.py",),
    "aaal_flight/core/ahc.py": (f"{_C}test_ahc.py",),
    "aaal_flight/core/po.py": (f"{_C}test_po_properties.py", f"{_C}test_projection_po.py"),
    "aaal_flight/core/projection.py": (f"{_C}test_projection_po.py",
                                       f"{_C}test_po_properties.py"),
    "aaal_flight/core/hybrid_logic.py": (f"{_C}test_hybrid_logic.py",),
    "aaal_flight/core/lead.py": (f"{_C}test_lead.py", f"{_C}test_controller.py"),
    "aaal_flight/core/controller.py": (f"{_C}test_controller.py", f"{_C}test_visibility.py"),
    "aaal_flight/core/compensators.py": (f"{_C}test_compensators.py", f"{_C}test_controller.py"),
    "aaal_flight/core/velocity_layer.py": (f"{_C}test_controller.py", f"{_C}test_anti_windup.py",
                                           f"{_C}test_shc.py", f"{_C}test_po_properties.py",
                                           f"{_C}test_projection_po.py"),
    "aaal_flight/core/position_layer.py": (f"{_C}test_position_layer.py",),
    "aaal_flight/core/visibility.py": (f"{_C}test_visibility.py",),
    "aaal_flight/estimation/aise.py": (f"{_E}test_aise.py", f"{_E}test_aise_reference.py",
                                       f"{_E}test_common.py"),
    "aaal_flight/estimation/kf.py": (f"{_E}test_kf.py", f"{_E}test_common.py"),
    # the fast start's fit (fit_harmonic) is stated in the acquisition's tests
    "aaal_flight/estimation/motion_kf.py": (f"{_E}test_motion_kf.py",
                                            f"{_E}test_motion_kf_reference.py",
                                            f"{_E}test_common.py", f"{_C}test_visibility.py"),
    "aaal_flight/estimation/factory.py": (f"{_E}test_factory.py", f"{_E}test_motion_kf.py"),
    "aaal_flight/estimation/passthrough.py": (f"{_E}test_common.py",),
    "safety/limits.py": (f"{_S}test_limits.py", f"{_S}test_supervisor.py"),
    "safety/fallback.py": (f"{_S}test_fallback.py", f"{_S}test_supervisor.py",
                           f"{_S}test_fence_brake_model.py"),
}

# mutmut's verdicts, as counted here
KILLED = {"killed", "timeout", "caught by type check", "segfault"}
SURVIVED = {"survived", "no tests"}
_NAME = re.compile(r"^\s*(?P<name>[\w.ǁ]+__mutmut_\d+): (?P<status>.+?)\s*$")
_MODULE = re.compile(r"^(?P<module>.+?)\.x[_ǁ]")


def _toml_list(items) -> str:
    return "[" + ", ".join(json.dumps(str(i)) for i in items) + "]"


def _prepare(work: Path, target: Target, modules: list[str]) -> None:
    for name in COPIED:
        src = ROOT / name
        if not src.exists():
            continue
        if src.is_dir():
            shutil.copytree(src, work / name, ignore=shutil.ignore_patterns(
                "__pycache__", "*.pyc", ".hypothesis", "mutants"))
        else:
            shutil.copy2(src, work / name)
    top = target.package.split("/")[0]
    tests = MODULE_TESTS.get(modules[0], target.tests) if len(modules) == 1 else target.tests
    selection = list(tests)
    # a module's own tests may sit in another package's folder: leave out every slow one
    for node in (n for t in TARGETS for n in t.deselect):
        if any(node.startswith(t) for t in tests):  # only those inside the selection
            selection += ["--deselect", node]
    only = modules or [f"{target.package}/*.py"]
    with open(work / "pyproject.toml", "a", encoding="utf-8") as f:
        f.write("\n[tool.mutmut]\n"
                f"source_paths = {_toml_list([top])}\n"
                f"only_mutate = {_toml_list(only)}\n"
                f"also_copy = {_toml_list([n for n in COPIED[:-1] if n not in (top, 'tests')])}\n"
                f"pytest_add_cli_args_test_selection = {_toml_list(selection)}\n"
                'pytest_add_cli_args = ["-p", "no:cacheprovider"]\n'
                "use_git_change_detection = false\n")


def _env(work: Path) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(work)  # the copy, not the editable install's tree
    env["HYPOTHESIS_PROFILE"] = "mutation"
    return env


def parse_results(text: str) -> dict[str, dict[str, list[str]]]:
    """``mutmut results --all true`` → {module: {status: [mutant names]}}."""
    out: dict[str, dict[str, list[str]]] = {}
    for line in text.splitlines():
        m = _NAME.match(line)
        if not m:
            continue
        name, status = m["name"], m["status"]
        mod = _MODULE.match(name)
        module = mod["module"] if mod else name.rsplit(".", 1)[0]
        out.setdefault(module, {}).setdefault(status, []).append(name)
    return out


def summarise(results: dict[str, dict[str, list[str]]]) -> list[dict]:
    rows = []
    for module in sorted(results):
        by = results[module]
        killed = sum(len(v) for k, v in by.items() if k in KILLED)
        survived = sum(len(v) for k, v in by.items() if k in SURVIVED)
        other = sum(len(v) for k, v in by.items() if k not in KILLED | SURVIVED)
        if killed == survived == 0 and set(by) == {"not checked"}:
            continue  # generated but outside --module: not part of this run
        rows.append({"module": module, "killed": killed, "survived": survived,
                     "other": other})
    return rows


def run_target(target: Target, modules: list[str], max_children: int, keep: Path | None,
               log) -> tuple[dict[str, dict[str, list[str]]], Path]:
    work = Path(tempfile.mkdtemp(prefix="aaal-mutation-", dir=keep))
    _prepare(work, target, modules)
    mutmut = [sys.executable, "-m", "mutmut"]
    run = subprocess.run([*mutmut, "run", "--max-children", str(max_children)], cwd=work,
                         env=_env(work), stdout=log, stderr=subprocess.STDOUT, check=False)
    res = subprocess.run([*mutmut, "results", "--all", "true"], cwd=work, env=_env(work),
                         capture_output=True, text=True, check=False)
    if run.returncode != 0:
        raise RuntimeError(f"mutmut failed on {target.package} (exit {run.returncode}); "
                           f"log in {getattr(log, 'name', 'stderr')}, tree in {work}")
    return parse_results(res.stdout), work


def read_kept(work: Path) -> dict[str, dict[str, list[str]]]:
    """The verdicts of a run kept with ``--keep`` (finished or not: unfinished mutants show
    as ``not checked``, counted in ``other``)."""
    res = subprocess.run([sys.executable, "-m", "mutmut", "results", "--all", "true"],
                         cwd=work, env=_env(work), capture_output=True, text=True, check=False)
    return parse_results(res.stdout)


def survivor_diffs(work: Path, names: list[str]) -> str:
    out = []
    for name in names:
        show = subprocess.run([sys.executable, "-m", "mutmut", "show", name], cwd=work,
                              env=_env(work), capture_output=True, text=True, check=False)
        out.append(f"### {name}\n\n```diff\n{show.stdout.strip()}\n```\n")
    return "\n".join(out)


def modules_of(target: Target) -> list[str]:
    """The package's modules, one mutmut run each (``__init__`` files hold nothing to mutate)."""
    return sorted(str(p.relative_to(ROOT)) for p in (ROOT / target.package).glob("*.py")
                  if p.name != "__init__.py")


def _commit() -> str:
    """HEAD, with ``+changes`` when the working tree (which is what is copied) differs."""
    out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                         text=True, check=False)
    dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=ROOT,
                           capture_output=True, text=True, check=False).stdout.strip()
    return (out.stdout.strip() or "unknown") + ("+changes" if dirty else "")


def load_record(path: Path) -> dict[str, dict]:
    """``--record`` file → {module file: its row (module, killed, survived, other, commit…)}."""
    if not path.exists():
        return {}
    return {r["file"]: r for r in json.loads(path.read_text(encoding="utf-8"))}


def save_record(path: Path, record: dict[str, dict]) -> None:
    path.write_text(json.dumps([record[k] for k in sorted(record)], indent=1) + "\n",
                    encoding="utf-8")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog="Packages and their tests:\n" + "\n".join(
                                     f"  {t.package}: {' '.join(t.tests)}" for t in TARGETS)
                                 + "\nModules with their own tests:\n" + "\n".join(
                                     f"  {m}: {' '.join(t)}" for m, t in MODULE_TESTS.items()))
    ap.add_argument("--package", action="append", choices=[t.package for t in TARGETS],
                    help="mutate only this package (repeatable; default all three)")
    ap.add_argument("--module", action="append", default=[], metavar="PATH",
                    help="mutate only this file, e.g. aaal_flight/core/po.py (repeatable)")
    ap.add_argument("--max-children", type=int, default=1,
                    help="mutants tested at once (default 1: the machine is shared)")
    ap.add_argument("--log", type=Path, help="mutmut's output (default: discarded)")
    ap.add_argument("--survivors", type=Path, metavar="FILE",
                    help="write every surviving mutant's diff (markdown) to FILE")
    ap.add_argument("--keep", type=Path, metavar="DIR",
                    help="make the mutated copies under DIR and keep them")
    ap.add_argument("--read", type=Path, nargs="+", metavar="DIR",
                    help="run nothing: summarise the copies kept by an earlier --keep run")
    ap.add_argument("--record", type=Path, metavar="FILE",
                    help="merge each module's result into this JSON file as soon as it is done")
    ap.add_argument("--resume", action="store_true",
                    help="with --record: skip the modules already recorded there")
    ap.add_argument("--json", action="store_true", help="print a JSON list of results")
    args = ap.parse_args(argv)
    if args.resume and not args.record:
        ap.error("--resume needs --record FILE")
    if args.read:
        rows = []
        for work in args.read:
            rows += summarise(read_kept(work))
        _print(rows, args.json)
        return 0

    targets = [t for t in TARGETS if not args.package or t.package in args.package]
    if args.module:
        targets = [t for t in targets if any(m.startswith(t.package + "/") for m in args.module)]
        if not targets:
            ap.error(f"--module {args.module} is in none of {[t.package for t in TARGETS]}")
    log = open(args.log, "a", encoding="utf-8") if args.log else subprocess.DEVNULL
    record = load_record(args.record) if args.record else {}
    rows: list[dict] = []
    diffs: list[str] = []
    try:
        for target in targets:
            mods = ([m for m in args.module if m.startswith(target.package + "/")]
                    or modules_of(target))
            for module in mods:
                if args.resume and module in record:
                    rows.append(record[module])
                    continue
                # the tree is copied when the module's run starts: stamp it then
                commit = _commit()
                stamp = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%dT%H:%MZ")
                results, work = run_target(target, [module], args.max_children, args.keep, log)
                done = summarise(results)
                rows += done
                if args.record:
                    for r in done:
                        record[module] = {**r, "file": module, "commit": commit, "at": stamp}
                    save_record(args.record, record)
                if args.survivors:
                    names = [n for by in results.values() for k, v in by.items()
                             if k in SURVIVED for n in v]
                    diffs.append(survivor_diffs(work, names))
                if args.keep is None:
                    shutil.rmtree(work, ignore_errors=True)
    finally:
        if args.log:
            log.close()
    if args.survivors:
        args.survivors.write_text("# Surviving mutants\n\n" + "\n".join(diffs),
                                  encoding="utf-8")
    _print(rows, args.json)
    return 0


def _print(rows: list[dict], as_json: bool) -> None:
    if as_json:
        print(json.dumps(rows, indent=1))
        return
    print(f"{'module':40s} {'killed':>7s} {'survived':>9s} {'other':>6s} {'killed %':>9s}")
    for r in rows:
        n = r["killed"] + r["survived"]
        pct = 100.0 * r["killed"] / n if n else float("nan")
        print(f"{r['module']:40s} {r['killed']:7d} {r['survived']:9d} {r['other']:6d} "
              f"{pct:8.1f}%")


if __name__ == "__main__":
    sys.exit(main())
