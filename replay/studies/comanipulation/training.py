"""The co-manipulation study's training step: synthesise the training trials, train the pattern
classifiers, hand the models to the study's pipelines.

A model made before into the same folder by the same training (the trials' bytes, the code
that trains, the package version: ``trained.json``) is kept.

A step (``replay.study.TrainingStep``) takes ``(out_dir, participants, trials, progress)`` and
returns the parameters to pass to the study's pipelines (the trained models' paths) and what the
design should record. Everything it writes lies under ``out_dir`` (the study's ``train/`` folder),
so a report rebuilt later shows the same training section.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any


def train_comanipulation(
    out: Path, participants: int, trials: int, progress: bool = True
) -> tuple[dict[str, dict[str, Any]], dict[str, Any]]:
    """The co-manipulation classifiers: ``participants`` × ``trials`` synthetic training trials
    (Tr-S1…Tr-S16 in turn), their 0.16 s feature windows labelled by the ground truth, then the
    Random Forest, the fitted rules and the thesis's rules (the quick grid: one configuration
    each, three cross-validations; ``replay train --grid full`` runs the study's whole grid on the
    same table), and a forest on the 15 force features (``force/``) for ``features=force``.

    The training trials are synthesised by the same scenario, world and sensing as the test
    trials (``robot/wrench`` is what the study's world writes in both; the robot of the training
    trials is the study's Table 4.1 robot, which pushes toward its scenario's target), so the
    classifier is trained on the sensor it meets in the test phase."""
    import json

    from replay import __version__
    from replay.atomic import atomic_path, write_text_atomic
    from replay.learn.cache import file_digest, source_digest
    from replay.learn.train import table_from_logs, train_models
    from replay.study_run import write_trials

    paths = write_trials("comanipulation", participants, trials, out / "logs", "training")
    params = {
        "comanip-ml": {
            "model": str((out / "models" / "rf.skops").resolve()),
            "model_force": str((out / "force" / "models" / "rf.skops").resolve()),
        },
        "comanip-rb": {
            "rules": str((out / "models" / "rules.json").resolve()),
            "rules_thesis": str((out / "models" / "rules-thesis.json").resolve()),
        },
    }
    made = ("models/rf.skops", "models/rules.json", "models/rules-thesis.json", "force/models/rf.skops")
    # what the models depend on: the trials' bytes, the code that trains, the package version
    key = {
        "data": file_digest(paths),
        "code": source_digest("replay.learn", "replay.features", __name__),
        "version": str(__version__),
    }
    kept = out / "trained.json"
    if kept.is_file() and all((out / f).is_file() for f in made):
        try:
            before = json.loads(kept.read_text())
        except ValueError:
            before = {}
        if before.get("key") == key:  # the same training would make the same files: kept
            if progress:
                print("co-manipulation classifiers: kept from an identical earlier training", flush=True)
            return params, before["design"]
    table = table_from_logs(paths)
    with atomic_path(out / "features.parquet") as tmp:
        table.to_parquet(tmp, index=False)
    say = (lambda msg: print(msg, flush=True)) if progress else None
    fams = ("rf", "rules", "rules-thesis")
    result = train_models(table, models=fams, grid="quick", out=out, progress=say)
    # the 15-feature forest, for comanip-ml's features=force (the 30 -> 15 reduction deployed)
    force = train_models(
        table, models=("rf",), features="force", grid="quick", out=out / "force", progress=say
    )
    best = {fam: info["accuracy"] for fam, info in result["summary"]["families"].items()}
    best["rf-force"] = force["summary"]["families"]["rf"]["accuracy"]
    design = {
        "training": {
            "participants": participants,
            "trials": trials,
            "windows": len(table),
            # windows outside every ground-truth segment (before the human has a target) are unlabelled
            "labels": {str(k): int(v) for k, v in table["label"].value_counts().sort_index().items() if k},
            "unlabelled_windows": int((table["label"] == "").sum()),
            "cv_accuracy": best,
        },
        # shown in the report, from the file the training wrote (relative to the comparison's folder)
        "sections": [{"title": "Training: the interaction-pattern classifiers", "file": "train/table43.md"}],
    }
    # written last: with it the models count as made by this training (a killed run trains again)
    write_text_atomic(kept, json.dumps({"key": key, "design": design}, indent=2, sort_keys=True) + "\n")
    return params, design
