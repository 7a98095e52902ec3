"""Training the pattern classifiers: scores, the report folder, determinism, the command."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from replay.features import FEATURE_NAMES, FORCE_FEATURE_NAMES, haptic_features
from replay.learn import load_model
from replay.learn.grids import configs
from replay.learn.train import train_models

ANGLE = {"WH": 0.0, "CD": np.pi / 2, "CP": np.pi}  # of the robot's force to the human's, in xy


def wrench_rows(labels: list[str], rng: np.random.Generator) -> np.ndarray:
    """Features of constant wrenches whose xy forces are aligned (WH), perpendicular (CD) or
    opposed (CP), with some scatter; torques at random (they carry no pattern here)."""
    n = len(labels)
    heading = rng.uniform(-np.pi, np.pi, n)
    rel = np.array([ANGLE[lb] for lb in labels]) + rng.normal(0, 0.08, n)
    a, b = rng.uniform(4, 12, n), rng.uniform(4, 12, n)
    f_h, f_r = np.zeros((n, 6)), np.zeros((n, 6))
    f_h[:, 0], f_h[:, 1] = a * np.cos(heading), a * np.sin(heading)
    f_r[:, 0], f_r[:, 1] = b * np.cos(heading + rel), b * np.sin(heading + rel)
    f_h[:, 2], f_r[:, 2] = rng.normal(0, 1, n), rng.normal(0, 1, n)
    f_h[:, 3:], f_r[:, 3:] = rng.normal(0, 0.5, (n, 3)), rng.normal(0, 0.5, (n, 3))
    return haptic_features(f_h, f_r)


def separable_table(participants: int = 6, trials: int = 26, windows: int = 6, seed: int = 0) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    parts = []
    for p in range(1, participants + 1):
        for t in range(1, trials + 1):
            labels = [("WH", "CD", "CP")[(t + k) % 3] for k in range(windows)]
            df = pd.DataFrame(wrench_rows(labels, rng), columns=FEATURE_NAMES)
            ids = {
                "log_id": f"P{p}-T{t}",
                "participant": f"P{p}",
                "trial": str(t),
                "condition": "",
                "start_ns": np.arange(windows, dtype=np.int64) * 160_000_000,
                "end_ns": np.arange(1, windows + 1, dtype=np.int64) * 160_000_000,
                "label": labels,
            }
            parts.append(pd.concat([pd.DataFrame(ids), df], axis=1))
    table = pd.concat(parts, ignore_index=True)
    table.loc[0, "label"] = ""  # an unlabelled window: left out
    return table


@pytest.fixture(scope="module")
def table() -> pd.DataFrame:
    return separable_table(participants=5, trials=23, windows=5)


def test_the_grids_are_the_studys():
    assert len(configs("rf")) == 2 * 3 * 2
    svm = configs("svm")
    assert len(svm) == 3 * 3 * 2 + 3 * 2
    assert {c["kernel"] for c in svm} == {"poly", "rbf"} and {c.get("degree") for c in svm} == {3, 4, 5, None}
    layers = [c["hidden_layer_sizes"] for c in configs("mlp")]
    assert layers[0] == (3, 3) and layers[-1] == (32, 16, 16, 8) and len(layers) == 6
    assert all(len(configs(f, "quick")) == 1 for f in ("rf", "svm", "mlp", "rules"))


def test_quick_training_separates_the_patterns(table, tmp_path):
    res = train_models(table, grid="quick", out=tmp_path / "r")
    s = res["summary"]
    assert s["schemes"] == ["kfold-5", "subject-4", "trial-22"]
    from replay.learn.cv import schemes, split
    from replay.learn.train import prepare_table

    rows = prepare_table(table, FEATURE_NAMES)[0]
    tested = sum(len(te) for sc in schemes("quick") for _, te in split(sc, rows, 0))
    assert len(rows) < tested < 3 * len(rows)
    assert s["table"]["rows"] == len(table) - 1 and s["table"]["dropped"]["unlabelled"] == 1
    for fam in ("rf", "svm", "mlp", "rules"):
        f = s["families"][fam]
        assert f["accuracy"] > 0.97, fam
        assert min(f["per_class"].values()) > 0.95, fam
        # held-out predictions over the 3 schemes: K-fold tests every row once, the two subset
        # schemes their draws' held-out participants / trials
        assert np.asarray(f["confusion"]).sum() == tested, fam
    th = s["families"]["rules"]["thresholds"]
    assert 0.1 < th["negotiation_cd"] < 0.45  # between opposed (~0) and perpendicular (~0.5) forces
    # the 30 -> 15 reduction keeps the force features, drops exactly the torque ones
    red = s["reduction"]
    assert red["features"] == list(FORCE_FEATURE_NAMES)
    assert (
        red["dropped"] == [n for n in FEATURE_NAMES if n.startswith("torque_")] and len(red["dropped"]) == 15
    )
    assert red["models"]["rf"]["accuracy"] > 0.97  # the torques carry nothing here
    imp = s["families"]["rf"]["importances"]
    assert set(imp["groups"]) == {f"plane:{p}" for p in ("xy", "xz", "yz")} | {
        "kind:force",
        "kind:torque",
    } | {
        "role:dyadic",
        "role:individual",
    }
    assert imp["groups"]["plane:xy"] > 0.5 and imp["groups"]["kind:force"] > 0.5
    # the saved models are the refitted ones, and load with their features
    b = load_model(tmp_path / "r" / "models" / "rf.skops")
    X = table[list(FEATURE_NAMES)].to_numpy()[1:]
    assert np.array_equal(b.predict(X), res["estimators"]["rf"].predict(X))
    assert b.meta["family"] == "rf" and b.meta["cv_accuracy"] == s["families"]["rf"]["accuracy"]


def test_the_report_has_table_43(table, tmp_path):
    out = tmp_path / "r"
    train_models(table, models=("rf", "rules"), grid="quick", out=out)
    names = {p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()}
    for f in (
        "table43.md", "table43.csv", "cv_scores.csv", "summary.json", "report.md", "reduction.md",
        "confusion_rf.csv", "confusion_rf.png", "confusion_rules.csv", "confusion_rules.png",
        "importances.csv", "importance_groups.csv", "importances.png",
        "models/rf.skops", "models/rules.skops", "models/rules.json",
    ):  # fmt: skip
        assert f in names, f
    t43 = pd.read_csv(out / "table43.csv")
    assert list(t43.columns) == ["model", "WH", "CD", "CP", "total"]
    assert list(t43.model) == ["Random forest", "Rule-based"]
    md = (out / "table43.md").read_text().splitlines()
    assert "| Model | WH (%) | CD (%) | CP (%) | Total (%) |" in md
    cm = pd.read_csv(out / "confusion_rf.csv", index_col=0)
    assert list(cm.index) == ["WH", "CD", "CP"] and list(cm.columns) == ["WH", "CD", "CP"]
    assert (out / "confusion_rf.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_force_features_train_15_inputs(table, tmp_path):
    res = train_models(table, models=("rf", "rules"), features="force", grid="quick", out=tmp_path / "f")
    assert res["summary"]["feature_names"] == list(FORCE_FEATURE_NAMES)
    assert res["estimators"]["rf"].n_features_in_ == 15
    assert res["summary"]["reduction"] is None
    b = load_model(tmp_path / "f" / "models" / "rf.skops")
    assert b.feature_names == FORCE_FEATURE_NAMES
    x30 = table[list(FEATURE_NAMES)].to_numpy()[5]
    assert b.predict_one(x30) == b.predict(x30[None])[0]


def test_twice_gives_identical_files_whatever_n_jobs(tmp_path):
    small = separable_table(participants=4, trials=22, windows=3, seed=3)
    a, b = tmp_path / "a", tmp_path / "b"
    kw = {"models": ("rf", "mlp", "rules"), "grid": "quick", "reduction": False}
    train_models(small, n_jobs=1, out=a, **kw)
    train_models(small, n_jobs=2, out=b, **kw)
    files = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file())
    for f in files:
        assert (a / f).read_bytes() == (b / f).read_bytes(), f


def test_the_full_grid_scores_every_configuration_on_ten_schemes(tmp_path):
    table = separable_table(participants=7, trials=27, windows=3)  # subject-6 and trial-26 need one more
    res = train_models(table, models=("rules",), grid="full", out=tmp_path / "g")
    s = res["summary"]
    assert len(s["schemes"]) == 10 and not s["skipped_schemes"]
    scores = pd.read_csv(tmp_path / "g" / "cv_scores.csv")
    assert list(scores.columns) == ["model", "config", "mean", *s["schemes"]]
    assert np.allclose(scores[s["schemes"]].mean(axis=1), scores["mean"], atol=1e-4)


def test_too_few_participants_skip_schemes_and_bad_input_fails(tmp_path):
    few = separable_table(participants=5, trials=26, windows=3, seed=1)
    s = train_models(few, models=("rules",), grid="full", reduction=False)["summary"]
    assert set(s["skipped_schemes"]) == {"subject-5", "subject-6", "trial-26"}
    assert "subject-4" in s["schemes"] and len(s["schemes"]) == 7
    with pytest.raises(ValueError, match="unknown model family 'knn'"):
        train_models(few, models=("knn",))
    with pytest.raises(ValueError, match="lacks the column"):
        train_models(few.drop(columns=["force_xy_team"]), models=("rules",))


def test_replay_train_command(table, tmp_path):
    from typer.testing import CliRunner

    from replay.cli import app

    path = tmp_path / "table.parquet"
    table.to_parquet(path, index=False)
    out = tmp_path / "out"
    r = CliRunner().invoke(
        app, ["train", str(path), "--out", str(out), "--models", "rf,rules", "--grid", "quick", "--jobs", "1"]
    )
    assert r.exit_code == 0, r.output
    assert "Random forest:" in r.output and "Rule-based:" in r.output
    assert (out / "table43.md").is_file() and (out / "models" / "rf.skops").is_file()
    r = CliRunner().invoke(app, ["train", str(path), "--out", str(out), "--models", "knn"])
    assert r.exit_code == 2 and "unknown model family" in r.output
    r = CliRunner().invoke(app, ["train", "--help"])
    assert r.exit_code == 0 and "--grid" in r.output and "Train the pattern classifiers" in r.output


def test_table_from_logs_takes_ground_truth_or_the_label_store(tmp_path):
    from replay.labeling import LabelStore
    from replay.labeling.store import LabelDoc
    from replay.learn.train import table_from_logs
    from replay.log import Segment
    from replay.readers.writers import write_log
    from replay.studies.comanipulation.scenario import synthesize

    paths, spans = [], []
    for trial in (5, 9):  # training scenarios with conflicts (WH then CP; CD then CP)
        log = synthesize(participant=1, trial=trial, seed=0, condition="training")
        paths.append(tmp_path / f"{log.metadata['log_id']}.mcap")
        write_log(log, paths[-1], "mcap")
        spans.append((min(int(st.t_ns[0]) for st in log.streams.values()), log.end_ns + 1))
    truth = table_from_logs(paths)
    assert set(truth.log_id) == {p.stem for p in paths}
    assert {"WH", "CD", "CP"} <= set(truth.label)  # the logs' ground-truth segments
    store = LabelStore(tmp_path / "labels")
    for p, (a, b) in zip(paths, spans, strict=True):  # one annotator calls it all CD
        store.save(LabelDoc(p.stem, "ann", (Segment(a, b, "CD", "ann"),), label_set="comanipulation"))
    mine = table_from_logs(paths, labels=tmp_path / "labels", annotator="ann", n_jobs=2)
    assert set(mine.label) == {"CD"} and len(mine) == len(truth)
    assert mine.drop(columns="label").equals(truth.drop(columns="label"))
    with pytest.raises(ValueError, match="no labels of .* by bob"):
        table_from_logs(paths, labels=tmp_path / "labels", annotator="bob")
