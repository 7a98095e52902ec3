"""The co-manipulation training step keeps models made by the same training, and only those."""

from __future__ import annotations

import json

import pytest

from replay.studies.comanipulation.training import train_comanipulation


# a design this small leaves a class out of some cross-validation folds: their per-class mean is empty
@pytest.mark.filterwarnings("ignore:Mean of empty slice:RuntimeWarning")
def test_a_second_identical_training_keeps_the_models_and_a_changed_one_trains_again(tmp_path):
    params, design = train_comanipulation(tmp_path, 2, 4, progress=False)
    models = tmp_path / "models"
    made = {f.name: (f.stat().st_mtime_ns, f.read_bytes()) for f in models.iterdir() if f.is_file()}
    again, design_again = train_comanipulation(tmp_path, 2, 4, progress=False)
    assert again == params and design_again == design
    assert {f.name: (f.stat().st_mtime_ns, f.read_bytes()) for f in models.iterdir() if f.is_file()} == made
    key = json.loads((tmp_path / "trained.json").read_text())["key"]
    train_comanipulation(tmp_path, 2, 5, progress=False)  # other trials: other data, trained again
    assert json.loads((tmp_path / "trained.json").read_text())["key"]["data"] != key["data"]
    assert (models / "rf.skops").stat().st_mtime_ns != made["rf.skops"][0]
