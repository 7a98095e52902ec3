"""Classifiers of co-manipulation patterns: voting, rules, model files, cross-validation."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from replay.features import FEATURE_NAMES, FEATURE_VERSION, FORCE_FEATURE_NAMES
from replay.features import PATTERNS as FEATURE_PATTERNS
from replay.learn import (
    PATTERNS,
    CompiledForest,
    RuleClassifier,
    VotingBuffer,
    best_split,
    load_model,
    save_model,
    vote_block,
)
from replay.learn.cv import SCHEMES, schemes, split

NEG, TEAM = FEATURE_NAMES.index("force_xy_negotiation"), FEATURE_NAMES.index("force_xy_team")


def test_patterns_match_the_features():
    assert PATTERNS == FEATURE_PATTERNS == ("WH", "CD", "CP")


# -- voting --------------------------------------------------------------------------------------
def test_voting_majority_of_the_last_n():
    buf = VotingBuffer(n=3)
    out = [buf.push(v) for v in [0, 0, 1, 1, 1, 2, 0, 2]]
    # windows: [0] [0 0] [0 0 1] [0 1 1] [1 1 1] [1 1 2] [1 2 0] (all tied -> newest) [2 0 2]
    assert out == [0, 0, 0, 1, 1, 1, 0, 2]


def test_voting_tie_goes_to_the_most_recent_of_the_tied():
    buf = VotingBuffer(n=4)
    # window [1 2 2 1]: 1 and 2 tie, the newest is 1; then [2 2 1 0]: 2 wins outright
    assert [buf.push(v) for v in [1, 2, 2, 1, 0]] == [1, 2, 2, 1, 2]
    buf = VotingBuffer(n=4)
    # [2 1]: tie, newest 1; [2 1 1 2]: tie, newest 2; [1 1 2 0]: 1 outright
    assert [buf.push(v) for v in [2, 1, 1, 2, 0]] == [2, 1, 1, 2, 1]
    # a tie the newest label is not part of: the tied label seen last wins
    buf = VotingBuffer(n=5)
    assert [buf.push(v) for v in [0, 1, 0, 1, 2]][-1] == 1


def test_voting_reset_and_bad_n():
    buf = VotingBuffer(n=3)
    for v in (2, 2, 2):
        buf.push(v)
    buf.reset()
    assert len(buf) == 0 and buf.push(1) == 1
    with pytest.raises(ValueError):
        VotingBuffer(0)
    with pytest.raises(ValueError):
        vote_block([0, 1], 0)


@pytest.mark.parametrize("n", [1, 2, 3, 5, 8, 25])
def test_vote_block_equals_the_buffer(n):
    rng = np.random.default_rng(n)
    # runs of labels with flicker, and -1 ("none") at the start, as a controller gives them
    seq = np.repeat(rng.integers(0, 3, 120), rng.integers(1, 6, 120))
    seq = np.where(rng.random(len(seq)) < 0.2, rng.integers(0, 3, len(seq)), seq)
    seq[:7] = -1
    buf = VotingBuffer(n)
    step = np.array([buf.push(int(v)) for v in seq])
    assert np.array_equal(vote_block(seq, n), step)
    assert vote_block([], n).shape == (0,)


# -- rules ---------------------------------------------------------------------------------------
def _row(neg: float, team: float) -> np.ndarray:
    x = np.full(len(FEATURE_NAMES), 0.5)
    x[NEG], x[TEAM] = neg, team
    return x


def test_rules_classify_by_the_declared_thresholds():
    clf = RuleClassifier(negotiation_wh=0.9, team_wh=0.95, negotiation_cd=0.4)
    cases = [
        ((0.95, 0.99), 0),  # both above: harmony
        ((0.95, 0.90), 1),  # team efficiency too low: a conflict, negotiation above 0.4: CD
        ((0.85, 0.99), 1),  # negotiation below 0.9
        ((0.30, 0.99), 2),  # opposed forces: CP
        ((0.40, 0.99), 2),  # thresholds are strict: 0.4 is not above 0.4
        ((0.90, 0.99), 1),
    ]
    X = np.array([_row(*c) for c, _ in cases])
    want = [w for _, w in cases]
    assert clf.predict(X).tolist() == want
    assert [clf.predict_one(x) for x in X] == want
    assert [clf.predict_one(x.tolist()) for x in X] == want
    # a DataFrame is read by column name, whatever its column order
    df = pd.DataFrame(X, columns=FEATURE_NAMES)[list(reversed(FEATURE_NAMES))]
    assert clf.predict(df).tolist() == want
    # the force-only 15 work as well
    force = RuleClassifier(feature_names=FORCE_FEATURE_NAMES)
    cols = [FEATURE_NAMES.index(n) for n in FORCE_FEATURE_NAMES]
    assert force.predict(X[:, cols]).tolist() == want


def test_best_split_separates_two_known_histograms():
    rng = np.random.default_rng(0)
    upper, lower = rng.uniform(0.7, 1.0, 500), rng.uniform(0.0, 0.5, 800)
    t = best_split(upper, lower, bins=100)
    assert 0.5 <= t <= 0.7  # in the gap ...
    assert abs(t - 0.6) < 0.02  # ... its middle
    # overlapping normals: the best edge lies where the densities cross, midway for equal spread
    up, lo = rng.normal(0.6, 0.05, 4000), rng.normal(0.4, 0.05, 4000)
    assert abs(best_split(up, lo, bins=200) - 0.5) < 0.02


def _rule_table(rng, n: int = 900) -> tuple[np.ndarray, np.ndarray]:
    """WH: negotiation 0.93..1 and team 0.97..1. CD: negotiation 0.55..0.85 with any team, or
    negotiation 0.93..1 with team 0.3..0.9 (so WH needs both tests). CP: negotiation 0..0.3."""
    y = rng.integers(0, 3, n)
    X = rng.uniform(0, 1, (n, len(FEATURE_NAMES)))
    half = rng.random(n) < 0.5
    cd_neg = np.where(half, rng.uniform(0.55, 0.85, n), rng.uniform(0.93, 1, n))
    cd_team = np.where(half, rng.uniform(0.3, 1, n), rng.uniform(0.3, 0.9, n))
    X[:, NEG] = np.select([y == 0, y == 1], [rng.uniform(0.93, 1, n), cd_neg], rng.uniform(0, 0.3, n))
    X[:, TEAM] = np.select([y == 0, y == 1], [rng.uniform(0.97, 1, n), cd_team], rng.uniform(0.3, 1, n))
    return X, y


def test_rules_fit_recovers_separating_thresholds():
    rng = np.random.default_rng(1)
    X, y = _rule_table(rng)
    clf = RuleClassifier(negotiation_wh=0.0, team_wh=0.0, negotiation_cd=0.0).fit(X, [PATTERNS[i] for i in y])
    th = clf.thresholds_
    # each lands in its gap, near the middle: 0.85..0.93, 0.90..0.97, 0.30..0.55
    assert 0.86 <= th["negotiation_wh"] <= 0.92
    assert 0.91 <= th["team_wh"] <= 0.96
    assert 0.35 <= th["negotiation_cd"] <= 0.50
    assert (clf.predict(X) == y).all()
    # method="separate": each threshold on its own, between two groups' histograms
    separate = RuleClassifier(method="separate").fit(X, y)
    assert separate.thresholds_["negotiation_cd"] == best_split(X[y == 1, NEG], X[y == 2, NEG])
    assert separate.thresholds_["team_wh"] == best_split(X[y == 0, TEAM], X[y != 0, TEAM])
    # the declared values are kept with derive=False, and the declared ones are what predict uses
    fixed = RuleClassifier(negotiation_wh=0.0, team_wh=0.0, derive=False).fit(X, y)
    assert fixed.thresholds_["negotiation_wh"] == 0.0
    assert (fixed.predict(X)[y == 2] == 0).all()  # everything passes the WH test
    with pytest.raises(ValueError, match="method"):
        RuleClassifier(method="magic").fit(X, y)


def test_rules_json_round_trip_and_clone(tmp_path):
    from sklearn.base import clone

    rng = np.random.default_rng(2)
    X, y = _rule_table(rng)
    clf = RuleClassifier().fit(X, y)
    path = clf.save_json(tmp_path / "rules.json")
    back = RuleClassifier.load_json(path)
    assert back.thresholds_ == clf.thresholds_
    assert (back.predict(X) == clf.predict(X)).all()
    assert clone(clf).get_params() == clf.get_params()
    (tmp_path / "bad.json").write_text('{"kind": "other"}')
    with pytest.raises(ValueError, match="bad.json"):
        RuleClassifier.load_json(tmp_path / "bad.json")
    with pytest.raises(ValueError, match="force_xy_team"):
        RuleClassifier(feature_names=("force_xy_negotiation",)).predict(X[:, :1])


# -- model files ----------------------------------------------------------------------------------
def _forest(n_features: int = 30, seed: int = 0):
    from sklearn.ensemble import RandomForestClassifier

    rng = np.random.default_rng(seed)
    X = rng.random((3000, n_features))
    y = ((X[:, 0] + X[:, 3] + 0.4 * rng.random(3000)) * 1.4).astype(int) % 3
    rf = RandomForestClassifier(n_estimators=30, max_depth=10, random_state=seed).fit(X[:1500], y[:1500])
    return rf, X[1500:]


def test_compiled_forest_equals_sklearn():
    rf, X = _forest()
    X = X.copy()
    X[::97, 3] = np.nan  # missing values take the side each split learnt for them
    cf = CompiledForest(rf)
    got = np.array([cf.predict_one(x) for x in X])
    assert len(X) >= 1000 and np.array_equal(got, rf.predict(X))
    p = np.array([cf.predict_proba_one(x) for x in X[:50]])
    assert np.array_equal(p, rf.predict_proba(X[:50]))  # the generated code adds as sklearn does
    walk = CompiledForest(rf)
    walk._code = False  # the array walk, used for trees too deep to nest as code
    assert np.array_equal([walk.predict_proba_one(x) for x in X[:200]], rf.predict_proba(X[:200]))


def test_save_load_round_trip(tmp_path):
    rf, X = _forest()
    meta = {"family": "rf", "cv_accuracy": 0.9}
    path = save_model(tmp_path / "rf.skops", rf, FEATURE_NAMES, meta)
    again = save_model(tmp_path / "rf2.skops", rf, FEATURE_NAMES, meta)
    assert path.read_bytes() == again.read_bytes()  # the same model, the same bytes
    b = load_model(path)
    assert b.feature_names == FEATURE_NAMES and b.feature_version == FEATURE_VERSION
    assert b.meta == meta
    assert np.array_equal(b.predict(X), rf.predict(X))
    assert [b.predict_one(x) for x in X[:300]] == rf.predict(X[:300]).tolist()
    # the file is a zip of skops' schema and arrays, never a pickle
    import zipfile

    assert "schema.json" in zipfile.ZipFile(path).namelist()


def test_force_only_model_takes_the_full_vector(tmp_path):
    rf, X = _forest(n_features=15, seed=3)
    path = save_model(tmp_path / "rf15.skops", rf, FORCE_FEATURE_NAMES)
    b = load_model(path)
    full = np.zeros((len(X), len(FEATURE_NAMES)))
    full[:, [FEATURE_NAMES.index(n) for n in FORCE_FEATURE_NAMES]] = X
    assert [b.predict_one(x) for x in full[:200]] == rf.predict(X[:200]).tolist()
    assert np.array_equal(b.predict(full), rf.predict(X))
    with pytest.raises(ValueError, match="15 features"):
        b.predict_one(np.zeros(7))


def test_rules_and_pipelines_round_trip(tmp_path):
    from replay.learn.grids import make_estimator

    rng = np.random.default_rng(4)
    X, y = _rule_table(rng, 400)
    for family, params in (
        ("rules", {}),
        ("svm", {"kernel": "rbf", "C": 1.0, "gamma": "scale"}),
        ("mlp", {"hidden_layer_sizes": (8, 8)}),
    ):
        est = make_estimator(family, params, seed=0).fit(X, y)
        b = load_model(save_model(tmp_path / f"{family}.skops", est, FEATURE_NAMES))
        assert (
            [b.predict_one(x) for x in X[:100]]
            == est.predict(X[:100]).tolist()
            == b.predict(X[:100]).tolist()
        )


def test_load_refuses_another_feature_version_or_list(tmp_path):
    rf, _ = _forest()
    path = save_model(tmp_path / "old.skops", rf, FEATURE_NAMES, feature_version="haptic-0")
    with pytest.raises(ValueError, match=r"old\.skops.*'haptic-0'.*" + FEATURE_VERSION):
        load_model(path)
    assert load_model(path, feature_version="haptic-0").feature_version == "haptic-0"
    path = save_model(tmp_path / "rf.skops", rf, FEATURE_NAMES)
    with pytest.raises(ValueError, match=r"rf\.skops.*features"):
        load_model(path, feature_names=FORCE_FEATURE_NAMES)
    renamed = [f"x{i}" for i in range(30)]
    with pytest.raises(ValueError, match=r"odd\.skops.*no longer exist"):
        load_model(save_model(tmp_path / "odd.skops", rf, renamed))
    (tmp_path / "junk.skops").write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="junk.skops"):
        load_model(tmp_path / "junk.skops")
    with pytest.raises(ValueError, match="takes 30 features"):
        save_model(tmp_path / "x.skops", rf, FORCE_FEATURE_NAMES)


def test_load_refuses_untrusted_types(tmp_path):
    import skops.io as sio

    from replay.learn.model_io import _canonical_zip

    class Odd:
        pass

    path = tmp_path / "odd.skops"
    path.write_bytes(_canonical_zip(sio.dumps({"format": "hrc-replay-model", "estimator": Odd()})))
    with pytest.raises(ValueError, match=r"odd\.skops.*does not trust"):
        load_model(path)


# -- cross-validation -----------------------------------------------------------------------------
def _cv_table(participants: int = 8, trials: int = 32, rows: int = 5) -> pd.DataFrame:
    p = np.repeat(np.arange(participants), trials * rows)
    t = np.tile(np.repeat(np.arange(trials), rows), participants)
    return pd.DataFrame(
        {
            "participant": [f"P{i}" for i in p],
            "trial": t.astype(str),
            "log_id": [f"P{a}-T{b}" for a, b in zip(p, t, strict=True)],
        }
    )


def test_the_ten_schemes_and_their_folds():
    table = _cv_table()
    assert [s.name for s in SCHEMES] == [
        "kfold-4", "kfold-5", "kfold-6", "kfold-8", "subject-4", "subject-5", "subject-6",
        "trial-22", "trial-24", "trial-26",
    ]  # fmt: skip
    assert [s.name for s in schemes("quick")] == ["kfold-5", "subject-4", "trial-22"]
    for s in SCHEMES:
        folds = split(s, table, seed=0)
        assert len(folds) == s.n_splits
        if s.kind == "kfold":  # K folds: every row tested once
            test_rows = np.sort(np.concatenate([te for _, te in folds]))
            assert np.array_equal(test_rows, np.arange(len(table)))
        for tr, te in folds:
            assert len(tr) + len(te) == len(table) and not set(tr) & set(te)
            if s.kind == "subject":  # N is the TRAINING subset: N participants, the rest tested
                assert table.participant.iloc[tr].nunique() == s.size
                assert table.participant.iloc[te].nunique() == 8 - s.size
                assert not set(table.participant.iloc[tr]) & set(table.participant.iloc[te])
            if s.kind == "trial":  # T trial numbers of every participant trained on, the rest tested
                assert table.trial.iloc[tr].nunique() == s.size
                assert table.trial.iloc[te].nunique() == 32 - s.size
                assert not set(table.trial.iloc[tr]) & set(table.trial.iloc[te])
                assert table.participant.iloc[tr].nunique() == 8  # every participant on both sides
        if s.kind != "kfold":  # the draws differ, and are the seed's
            assert len({tuple(tr) for tr, _ in folds}) == len(folds)
            again = split(s, table, seed=0)
            assert all(np.array_equal(a[0], b[0]) for a, b in zip(folds, again, strict=True))
    # K-fold is shuffled by the seed, reproducibly
    a, b, c = (split(SCHEMES[0], table, seed=s)[0][1] for s in (0, 0, 1))
    assert np.array_equal(a, b) and not np.array_equal(a, c)


def test_a_scheme_needs_enough_groups():
    with pytest.raises(ValueError, match="subject-6 needs at least 7 participants, the table has 6"):
        split(SCHEMES[6], _cv_table(participants=6), seed=0)
    split(SCHEMES[6], _cv_table(participants=7), seed=0)  # 6 to train on, 1 to test
    with pytest.raises(ValueError, match="trial-26 needs at least 27 trial numbers, the table has 26"):
        split(SCHEMES[9], _cv_table(trials=26), seed=0)


def test_model_and_policy_metadata_must_be_plain_json():
    import pytest

    from replay.learn.model_io import plain_meta

    assert plain_meta({"b": 1, "a": [1, 2]}) == {"a": [1, 2], "b": 1}
    with pytest.raises(ValueError, match="^model metadata must be plain JSON data"):
        plain_meta({"x": object()})
    with pytest.raises(ValueError, match="^policy metadata must be plain JSON data"):
        plain_meta({"x": object()}, "policy")


def test_the_thesis_rules_keep_the_published_wh_thresholds_and_derive_cd_cp():
    from replay.features import FEATURE_NAMES
    from replay.learn.rules import THESIS_WH, RuleClassifier

    rng = np.random.default_rng(0)
    n = 300
    X = np.full((3 * n, len(FEATURE_NAMES)), 0.5)
    i, j = FEATURE_NAMES.index("force_xy_negotiation"), FEATURE_NAMES.index("force_xy_team")
    # WH: negotiation ~0.8, team ~0.85 (below the thesis's 0.90/0.95); CD: negotiation ~0.5; CP ~0.1
    X[:n, i], X[:n, j] = rng.normal(0.8, 0.02, n), rng.normal(0.85, 0.02, n)
    X[n : 2 * n, i], X[n : 2 * n, j] = rng.normal(0.5, 0.03, n), rng.normal(0.6, 0.05, n)
    X[2 * n :, i], X[2 * n :, j] = rng.normal(0.1, 0.03, n), rng.normal(0.2, 0.05, n)
    y = np.repeat([0, 1, 2], n)
    thesis = RuleClassifier(variant="thesis").fit(X, y)
    fitted = RuleClassifier().fit(X, y)
    assert (
        {k: thesis.thresholds_[k] for k in THESIS_WH} == THESIS_WH == {"negotiation_wh": 0.9, "team_wh": 0.95}
    )
    assert 0.2 < thesis.thresholds_["negotiation_cd"] < 0.4  # the CD/CP gap, derived
    # the published WH test takes none of these WH windows (they are below it); the fitted one does
    assert (thesis.predict(X[:n]) == 0).mean() == 0 and (fitted.predict(X[:n]) == 0).mean() > 0.95
    assert (thesis.predict(X[n:]) == y[n:]).mean() > 0.99  # CD and CP still told apart
    back = RuleClassifier.from_json(thesis.to_json())
    assert back.variant == "thesis" and back.thresholds_ == thesis.thresholds_
    with pytest.raises(ValueError, match="variant must be one of fitted, thesis"):
        RuleClassifier(variant="paper").fit(X, y)
