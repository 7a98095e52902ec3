"""The committed reference reports (reports/) are what the code makes: the fastest is rebuilt."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

REPORTS = Path(__file__).resolve().parents[2] / "reports"


def test_the_assembly_reference_report_is_rebuilt(tmp_path):
    """The assembly preset at its full design (15 participants, closed loop) gives the committed
    metrics.parquet's table: every label and unit exactly, every value to 1e-12 relative. The
    whole pipeline from synthesis to metrics is deterministic on one machine (numpy and pinocchio
    only; no BLAS-dependent sums in this study); a newer numpy or pinocchio moves last bits (4e-15
    relative in 59 of 1290 values with pin 4.1.0 and numpy 2.4.6), and a newer pyarrow lays the
    same table out in other bytes."""
    committed = REPORTS / "assembly" / "metrics.parquet"
    if not committed.is_file():
        pytest.skip("reports/assembly has not been built (make reports)")
    from replay.study_run import run_study

    run_study("assembly", tmp_path, progress=False)
    made, kept = pq.read_table(tmp_path / "metrics.parquet"), pq.read_table(committed)
    assert made.schema.equals(kept.schema, check_metadata=True)
    assert made.num_rows == kept.num_rows
    for name in made.column_names:
        if name != "value":
            assert made[name].equals(kept[name]), name
    new, old = made["value"].to_numpy(), kept["value"].to_numpy()
    np.testing.assert_allclose(new, old, rtol=1e-12, atol=0, equal_nan=True)
    assert np.array_equal(np.isnan(new), np.isnan(old))


def test_the_readme_lists_every_finding_of_the_reports():
    readme = (REPORTS / "README.md").read_text()
    for findings in sorted(REPORTS.glob("*/findings.json")):
        for f in json.loads(findings.read_text()):
            assert f"| {f['claim']} | {f['result']} |" in readme, (findings.parent.name, f["claim"])
