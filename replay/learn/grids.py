"""The study's hyper-parameter grids, as data, and the estimators they describe.

- ``rf``: RandomForestClassifier, trees 10 or 50, depth 2, 5 or 10, min. samples to split 2 or
  5 (12 configurations).
- ``svm``: SVC on standardised features, C 0.1, 1 or 10; a polynomial kernel of degree 3, 4 or
  5, or an RBF kernel; gamma "scale" or "auto" (3 × (3 + 1) × 2 = 24 configurations).
- ``mlp``: MLPClassifier on standardised features, layer sizes from (3, 3) up to
  (32, 16, 16, 8). The thesis's grid has 8 shapes; this repository records only those two ends
  (issue #5: "(3,3) … (32,16,16,8)"), so the other shapes are ours, not the thesis's: six in all,
  doubling the width or adding a layer at a time: (3, 3), (8, 8), (16, 8), (16, 16, 8),
  (32, 16, 8), (32, 16, 16, 8). The thesis's missing five (issue #17 counts 3 of its 8 among
  ours, without saying which) are to be added when its text is at hand. Trained by L-BFGS,
  at most 75 iterations, which scikit-learn recommends for small training sets: on the ~1500
  rows we cross-validate on, on the study preset's training table, it reached Adam's accuracy
  (within a point) at a third of Adam's time, and 75 iterations lost less than a point against
  300 at a quarter of the time (measured with the previous sensing).
- ``rules``: the RuleClassifier, its thresholds derived from the training histograms (the
  ``fitted`` variant, this project's);
- ``rules-thesis``: the RuleClassifier's ``thesis`` variant, the study's published WH thresholds
  (negotiation xy > 0.90, team xy > 0.95) with the CD/CP threshold derived (see rules.py).

``grid="quick"`` takes one configuration per family (marked below), for a smoke run.
Every random estimator gets the run's seed, so the same data give the same models.
"""

from __future__ import annotations

from typing import Any

from sklearn.model_selection import ParameterGrid

FAMILIES = ("rf", "svm", "mlp", "rules", "rules-thesis")
NAMES = {
    "rf": "Random forest",
    "svm": "SVM",
    "mlp": "MLP",
    "rules": "Rule-based",
    "rules-thesis": "Rule-based (thesis's WH thresholds)",
}

MLP_LAYERS = ((3, 3), (8, 8), (16, 8), (16, 16, 8), (32, 16, 8), (32, 16, 16, 8))

GRIDS: dict[str, list[dict[str, list[Any]]]] = {
    "rf": [{"n_estimators": [10, 50], "max_depth": [2, 5, 10], "min_samples_split": [2, 5]}],
    "svm": [
        {"kernel": ["poly"], "C": [0.1, 1.0, 10.0], "degree": [3, 4, 5], "gamma": ["scale", "auto"]},
        {"kernel": ["rbf"], "C": [0.1, 1.0, 10.0], "gamma": ["scale", "auto"]},
    ],
    "mlp": [{"hidden_layer_sizes": list(MLP_LAYERS)}],
    "rules": [{}],
    "rules-thesis": [{}],
}

QUICK: dict[str, dict[str, Any]] = {
    "rf": {"max_depth": 10, "min_samples_split": 2, "n_estimators": 50},
    "svm": {"C": 10.0, "gamma": "scale", "kernel": "rbf"},
    "mlp": {"hidden_layer_sizes": (16, 8)},
    "rules": {},
    "rules-thesis": {},
}


def configs(family: str, grid: str = "full") -> list[dict[str, Any]]:
    """The configurations of one family, in a fixed order."""
    if family not in FAMILIES:
        raise ValueError(f"unknown model family {family!r}; known: {', '.join(FAMILIES)}")
    if grid == "quick":
        return [dict(QUICK[family])]
    if grid != "full":
        raise ValueError(f"grid must be quick or full, not {grid!r}")
    return [dict(sorted(p.items())) for p in ParameterGrid(GRIDS[family])]


def config_label(params: dict[str, Any]) -> str:
    """A short, stable name of a configuration: ``C=1 degree=3 gamma=scale kernel=poly``."""

    def fmt(v: Any) -> str:
        if isinstance(v, tuple | list):
            return "(" + ",".join(str(x) for x in v) + ")"
        return f"{v:g}" if isinstance(v, float) else str(v)

    return " ".join(f"{k}={fmt(v)}" for k, v in sorted(params.items())) or "derived thresholds"


def make_estimator(family: str, params: dict[str, Any], seed: int = 0, feature_names=None):
    """A fresh, unfitted estimator of a family with the given configuration."""
    from sklearn.pipeline import Pipeline
    from sklearn.preprocessing import StandardScaler

    if family == "rf":
        from sklearn.ensemble import RandomForestClassifier

        return RandomForestClassifier(random_state=seed, n_jobs=1, **params)
    if family == "svm":
        from sklearn.svm import SVC

        p = dict(params)
        if p.get("kernel") != "poly":
            p.pop("degree", None)
        # a large kernel cache: the fits are small, and the cache decides their speed
        return Pipeline([("scale", StandardScaler()), ("svc", SVC(cache_size=500, **p))])
    if family == "mlp":
        from sklearn.neural_network import MLPClassifier

        p = dict(params)
        p["hidden_layer_sizes"] = tuple(p["hidden_layer_sizes"])
        mlp = MLPClassifier(solver="lbfgs", max_iter=75, random_state=seed, **p)
        return Pipeline([("scale", StandardScaler()), ("mlp", mlp)])
    if family in ("rules", "rules-thesis"):
        from .rules import RuleClassifier

        names = None if feature_names is None else tuple(feature_names)
        variant = "thesis" if family == "rules-thesis" else "fitted"
        return RuleClassifier(feature_names=names, variant=variant, **params)
    raise ValueError(f"unknown model family {family!r}; known: {', '.join(FAMILIES)}")


__all__ = ["FAMILIES", "GRIDS", "MLP_LAYERS", "NAMES", "QUICK", "config_label", "configs", "make_estimator"]
