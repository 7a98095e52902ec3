"""Training steps of study presets: synthesise the training trials, train, hand over the models.

A step takes ``(out_dir, participants, trials, progress)`` and returns the parameters to pass
to the preset's pipelines (the trained models' paths) and what the design should record.
Everything a step writes lies under ``out_dir`` (the preset's ``train/`` folder), so a report
rebuilt later shows the same training section.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from .training_cotransport import train_cotransport  # the co-transport policies (issue #8)

Step = Callable[[Path, int, int, bool], tuple[dict[str, dict[str, Any]], dict[str, Any]]]


def train_comanipulation(
    out: Path, participants: int, trials: int, progress: bool = True
) -> tuple[dict[str, dict[str, Any]], dict[str, Any]]:
    """The co-manipulation classifiers: ``participants`` × ``trials`` synthetic training trials
    (Tr-S1…Tr-S16 in turn), their 0.16 s feature windows labelled by the ground truth, then the
    Random Forest and the rules (the quick grid: one configuration each, three cross-validations;
    ``replay train --grid full`` runs the study's whole grid on the same table)."""
    from ..learn.train import table_from_logs, train_models
    from .presets import write_trials

    paths = write_trials("comanipulation", participants, trials, out / "logs", "training")
    table = table_from_logs(paths)
    table.to_parquet(out / "features.parquet", index=False)
    say = (lambda msg: print(msg, flush=True)) if progress else None
    result = train_models(table, models=("rf", "rules"), grid="quick", out=out, progress=say)
    params = {
        "comanip-ml": {"model": str((out / "models" / "rf.skops").resolve())},
        "comanip-rb": {"rules": str((out / "models" / "rules.json").resolve())},
    }
    best = {fam: info["accuracy"] for fam, info in result["summary"]["families"].items()}
    design = {
        "training": {
            "participants": participants,
            "trials": trials,
            "windows": len(table),
            # windows outside every ground-truth segment (before the human has a target) are unlabelled
            "labels": {str(k): int(v) for k, v in table["label"].value_counts().sort_index().items() if k},
            "unlabelled_windows": int((table["label"] == "").sum()),
            "cv_accuracy": best,
        }
    }
    return params, design


TRAINING: dict[str, Step] = {"comanipulation": train_comanipulation, "cotransport": train_cotransport}
