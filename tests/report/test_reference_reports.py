"""The committed reference reports (reports/) are what the code makes: the fastest is rebuilt."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

REPORTS = Path(__file__).resolve().parents[2] / "reports"


def test_the_assembly_reference_report_is_rebuilt_byte_for_byte(tmp_path):
    """The assembly preset at its full design (15 participants, closed loop) gives exactly the
    committed metrics.parquet: the whole pipeline from synthesis to metrics is deterministic (numpy
    and pinocchio only; no BLAS-dependent sums in this study)."""
    committed = REPORTS / "assembly" / "metrics.parquet"
    if not committed.is_file():
        pytest.skip("reports/assembly has not been built (make reports)")
    from replay.study_run import run_study

    run_study("assembly", tmp_path, progress=False)
    assert (tmp_path / "metrics.parquet").read_bytes() == committed.read_bytes()


def test_the_readme_lists_every_finding_of_the_reports():
    readme = (REPORTS / "README.md").read_text()
    for findings in sorted(REPORTS.glob("*/findings.json")):
        for f in json.loads(findings.read_text()):
            assert f"| {f['claim']} | {f['result']} |" in readme, (findings.parent.name, f["claim"])
