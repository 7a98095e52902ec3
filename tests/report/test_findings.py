"""Published findings checked against a summary, and the Latin-square order of conditions."""

from __future__ import annotations

import pytest

from replay.report.findings import check, markdown
from replay.study import get_study
from replay.study_run import latin_square, shrunk_training

SUMMARY = {
    "metrics": {
        "force": {
            "cells": [
                {"pipeline": "a", "mean": 8.0},
                {"pipeline": "b", "mean": 3.0},
                {"pipeline": "c", "mean": 5.0},
            ]
        },
        "acc": {"cells": [{"pipeline": "a", "mean": 0.9}, {"pipeline": "b", "mean": 0.8}]},
        "acc_raw": {"cells": [{"pipeline": "a", "mean": 0.85}, {"pipeline": "b", "mean": 0.82}]},
        "empty": {"cells": [{"pipeline": "a", "mean": float("nan")}]},
    }
}


@pytest.mark.parametrize(
    "finding, result",
    [
        ({"metric": "force", "pipeline": "a", "rank": "highest"}, "reproduced"),
        ({"metric": "force", "pipeline": "c", "rank": "lowest"}, "not reproduced"),
        ({"metric": "force", "pipeline": "b", "below": "c"}, "reproduced"),
        ({"metric": "force", "pipeline": "b", "above": "c"}, "not reproduced"),
        ({"metric": "acc", "above_metric": "acc_raw", "pipelines": ["a"]}, "reproduced"),
        ({"metric": "acc", "above_metric": "acc_raw", "pipelines": ["a", "b"]}, "not reproduced"),
        ({"metric": "empty", "pipeline": "a", "rank": "highest"}, "not checked"),
        ({"metric": "missing", "pipeline": "a", "below": "b"}, "not checked"),
    ],
)
def test_findings_are_checked_on_the_means(finding, result):
    out = check({"claim": "x", **finding}, SUMMARY)
    assert out["result"] == result


def test_findings_table_and_a_malformed_finding():
    lines = markdown(
        [check({"claim": "a pushes most", "metric": "force", "pipeline": "a", "rank": "highest"}, SUMMARY)]
    )
    assert lines[-1].startswith("| a pushes most | reproduced | force: a 8, c 5, b 3 |")
    with pytest.raises(ValueError, match="has no rank"):
        check({"claim": "odd", "metric": "force"}, SUMMARY)


def test_balanced_latin_square():
    for k in (2, 3, 4, 5):
        rows = latin_square(k)
        assert all(sorted(r) == list(range(k)) for r in rows)  # each row an order of all conditions
        assert all(sorted(col) == list(range(k)) for col in zip(*rows, strict=True))  # each position once
    rows = latin_square(4)
    pairs = {(r[i], r[i + 1]) for r in rows for i in range(3)}
    assert len(pairs) == 12  # with four conditions, every ordered pair follows once (Williams)


def test_training_design_shrinks_with_the_test_design():
    p = get_study("comanipulation")
    full, train = (p.participants, p.trials), (p.training.participants, p.training.trials)
    assert shrunk_training(full, train, 20, 10) == (8, 32)
    assert shrunk_training(full, train, 2, 2) == (2, 16)
    assert shrunk_training(full, train, 10, 10) == (4, 32)
