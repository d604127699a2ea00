"""aaal faults: progress through tqdm (one bar over the rows), silent when stderr is not a
terminal, the --json output unchanged (a list of row objects)."""

import argparse
import json

from aaal_flight.commands import faults as faults_cmd
from aaal_flight.harness.faults import runner
from aaal_flight.harness.faults.catalogue import FAULTS, RowResult


def test_that_the_matrix_progress_is_silent_off_a_terminal_and_json_unchanged(
        monkeypatch, capsys, tmp_path):
    seen = []

    async def fake_matrix(rows, mopts, progress, row_done):
        # the matrix's own work is a dry run per row (tests/aaal_flight/harness): here only
        # what the command does with the progress and the rows
        out = []
        for spec, q in rows:
            progress(f"{spec.name} q={q}: flying")
            r = RowResult(fault=spec.name, q=q, expected_action="x", time_bound_s=1.0)
            out.append(r)
            row_done(r)
            seen.append(spec.name)
        return out

    monkeypatch.setattr(runner, "run_matrix", fake_matrix)
    args = argparse.Namespace(only=[FAULTS[0].name], q=None, ci=False,
                              log_dir=str(tmp_path), json=True)
    faults_cmd.run(args)
    out, err = capsys.readouterr()
    assert seen and err == ""  # stderr is not a terminal here: no bar, no lines
    rows = json.loads(out)
    assert [r["fault"] for r in rows] == seen
