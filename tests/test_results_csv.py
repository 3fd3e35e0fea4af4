"""``results.csv`` cell by cell: each cell is ``repr`` of the recorded float (round-trips
exactly), no cell is quoted, one row per sample (the writer
formats rows itself instead of through ``csv.writer``; the two must agree).  The recording
contract keeps every value finite."""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np
from viz_fixtures import synthetic_arrays

from niswarm.orchestrator.results import load_recording, write_csv


def test_every_cell_is_the_recorded_float(tmp_path: Path) -> None:
    arrays = synthetic_arrays(n=301)
    arrays["u"][5, 0, 0], arrays["u"][6, 1, 2], arrays["e"][7, 2, 1] = 5e-324, -1.0e300, -0.0
    arrays["xi"][8, 3, 0] = 0.1 + 0.2  # 0.30000000000000004: the shortest repr, not %g
    np.savez(tmp_path / "results.npz", **arrays)
    rec = load_recording(tmp_path)
    write_csv(tmp_path / "results.csv", rec)
    text = (tmp_path / "results.csv").read_text()
    rows = list(csv.reader(io.StringIO(text)))
    again = io.StringIO()
    csv.writer(again, lineterminator="\n").writerows(rows)
    assert again.getvalue() == text  # what csv.writer writes for the same cells: nothing quoted
    header, body = rows[0], rows[1:]
    assert len(body) == 301 and header[0] == "time"
    agents, targets = list(rec.agents), list(rec.targets)
    for j, name in enumerate(header):
        if name == "time":
            expected = rec.t
        else:
            who, signal, axis = name.split(".")
            comp = ("wxyz" if signal == "q" else "xyz").index(axis)
            data = getattr(rec, signal)
            source = data[:, targets.index(who)] if signal == "r" else data[:, agents.index(who)]
            expected = source[:, comp]
        assert [row[j] for row in body] == [repr(float(v)) for v in expected], name
    assert all(s in text for s in ("5e-324", "-1e+300", "-0.0", "0.30000000000000004"))
