"""Training the pattern classifiers: grid search scored by ten cross-validations, and a report.

``train_models(table, ...)`` takes a labelled feature table (columns ``participant``,
``trial``, ``log_id``, ``label`` and the features, as ``replay.features.feature_table``
writes it; rows without a WH/CD/CP label or with a missing feature are left out), and for each
model family (``rf``, ``svm``, ``mlp``, ``rules``):

1. scores every configuration of its grid (replay/learn/grids.py) by the mean accuracy over
   the cross-validation schemes (replay/learn/cv.py: ten, or three with ``grid="quick"``);
2. takes the best (the first in grid order among equal scores) and reports its per-class
   accuracy (the share of each class's held-out rows predicted right, averaged over the
   schemes) and total accuracy (the CV score): the rows of the study's Table 4.3; and its
   confusion matrix (held-out counts summed over the schemes);
3. refits it on the training rows and keeps the model;
4. for the random forest, its impurity importances, summed by plane, kind and role;
5. with ``features="all"``, the 30 → 15 reduction: the best configurations scored again on
   the 15 force features only (the torque features dropped), with the same folds.

Feasibility: the study's table (8 participants × 32 trials × ~20 s, ~32 000 windows of
0.16 s) times 42 configurations × 41 fits (23 K-fold folds, 6 subset schemes × 3 draws) is
too much for a small machine, and consecutive windows of a trial are nearly the same sample
anyway. So each family is cross-validated on a seeded random subset of at most
``CV_ROWS[family]`` rows (the same subset for all its configurations, folds drawn on it), and
SVM and MLP are refitted on at most
``REFIT_ROWS[family]`` rows; the report says which sizes were used. All randomness comes from
``seed`` and every fit runs single-threaded, so the same table gives the same files whatever
``n_jobs`` is.
"""

from __future__ import annotations

import hashlib
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .cv import Scheme, feasible, schemes, split
from .grids import FAMILIES, NAMES, config_label, configs, make_estimator
from .rules import PATTERNS, encode_labels

#: Rows each family is cross-validated on (None: all); see the module text.
CV_ROWS: dict[str, int | None] = {"rf": 2000, "svm": 1000, "mlp": 1500, "rules": None, "rules-thesis": None}
#: Rows the best configuration is refitted on (None: all).
REFIT_ROWS: dict[str, int | None] = {
    "rf": None, "svm": 8000, "mlp": 8000, "rules": None, "rules-thesis": None,
}  # fmt: skip


def _feature_names(features: str) -> tuple[str, ...]:
    from ..features import FEATURE_NAMES, FORCE_FEATURE_NAMES

    if features == "all":
        return tuple(FEATURE_NAMES)
    if features == "force":
        return tuple(FORCE_FEATURE_NAMES)
    raise ValueError(f"features must be all or force, not {features!r}")


def prepare_table(table: pd.DataFrame, feature_names: Sequence[str]) -> tuple[pd.DataFrame, dict[str, int]]:
    """The trainable rows, in a fixed order, and how many rows were left out and why."""
    need = ["participant", "label", *feature_names]
    missing = [c for c in need if c not in table.columns]
    if missing:
        raise ValueError(f"the feature table lacks the column(s) {', '.join(missing)}")
    if "trial" not in table.columns and "log_id" not in table.columns:
        raise ValueError("the feature table needs a trial or log_id column")
    labelled = table["label"].astype(str).isin(PATTERNS)
    finite = np.isfinite(table[list(feature_names)].to_numpy(dtype=float)).all(axis=1)
    keep = table[labelled.to_numpy() & finite].copy()
    order = [c for c in ("participant", "log_id", "trial", "start_ns") if c in keep.columns]
    keep = keep.sort_values(order, kind="stable").reset_index(drop=True)
    dropped = {"unlabelled": int((~labelled).sum()), "missing_features": int((labelled & ~finite).sum())}
    if not len(keep):
        raise ValueError("the feature table has no rows labelled WH, CD or CP with all features")
    return keep, dropped


def table_digest(table: pd.DataFrame, feature_names: Sequence[str]) -> str:
    cols = [c for c in ("log_id", "participant", "trial", "start_ns", "label") if c in table.columns]
    h = pd.util.hash_pandas_object(table[cols + list(feature_names)], index=False)
    return "sha256:" + hashlib.sha256(h.to_numpy().tobytes()).hexdigest()


def _subset(n: int, cap: int | None, seed: int) -> np.ndarray:
    if cap is None or n <= cap:
        return np.arange(n)
    return np.sort(np.random.default_rng(seed).choice(n, size=cap, replace=False))


def _out_of_fold(family: str, params: dict, seed: int, names, X, y, folds) -> list[np.ndarray]:
    """Each fold's test predictions of one configuration, fitted on the fold's training rows."""
    from sklearn.exceptions import ConvergenceWarning
    from threadpoolctl import threadpool_limits

    out = []
    with warnings.catch_warnings(), threadpool_limits(1):
        warnings.simplefilter("ignore", ConvergenceWarning)
        for tr, te in folds:
            est = make_estimator(family, params, seed, names).fit(X[tr], y[tr])
            out.append(est.predict(X[te]).astype(np.int8))
    return out


def _per_class(y: np.ndarray, pred: np.ndarray) -> list[float]:
    return [
        float((pred[y == k] == k).mean()) if (y == k).any() else float("nan") for k in range(len(PATTERNS))
    ]


def _confusion(y: np.ndarray, pred: np.ndarray) -> np.ndarray:
    m = np.zeros((len(PATTERNS), len(PATTERNS)), dtype=np.int64)
    np.add.at(m, (y, pred.astype(np.int64)), 1)
    return m


#: Folds per parallel task: small enough to spread an 8-fold scheme over the workers.
CHUNK = 4


def _cv(fam, cfgs, seed, names, X, y, schemes_folds, n_jobs) -> list[list[tuple[np.ndarray, np.ndarray]]]:
    """Per configuration and scheme: (tested row indices, their predictions), all folds or
    draws pooled in order (a training-subset scheme may test a row once per draw)."""
    tasks = [
        (ci, si, folds[a : a + CHUNK])
        for ci in range(len(cfgs))
        for si, folds in enumerate(schemes_folds)
        for a in range(0, len(folds), CHUNK)
    ]
    args = [(fam, cfgs[ci], seed, names, X, y, chunk) for ci, _, chunk in tasks]
    if n_jobs == 1:
        done = [_out_of_fold(*a) for a in args]
    else:
        from joblib import Parallel, delayed

        done = Parallel(n_jobs=n_jobs, max_nbytes="64K")(delayed(_out_of_fold)(*a) for a in args)
    parts: list[list[list]] = [[[] for _ in schemes_folds] for _ in cfgs]
    for (ci, si, chunk), got in zip(tasks, done, strict=True):
        for (_, te), p in zip(chunk, got, strict=True):
            parts[ci][si].append((te, p))
    return [
        [
            (np.concatenate([te for te, _ in ps]), np.concatenate([p for _, p in ps]).astype(np.int8))
            for ps in per_scheme
        ]
        for per_scheme in parts
    ]


def train_models(
    table: pd.DataFrame,
    models: Sequence[str] = ("rf", "svm", "mlp", "rules"),
    features: str = "all",
    grid: str = "full",
    n_jobs: int = 1,
    seed: int = 0,
    reduction: bool = True,
    cv_rows: dict[str, int | None] | None = None,
    refit_rows: dict[str, int | None] | None = None,
    progress: Callable[[str], None] | None = None,
    out: str | Path | None = None,
) -> dict[str, Any]:
    """Grid search, scores, the best models refitted, importances (see the module text).

    Returns a dict: ``summary`` (plain JSON data: design, every configuration's scores, per
    family the best configuration, its per-class accuracy, confusion matrix, and the reduction),
    ``estimators`` (family -> the refitted best estimator) and ``feature_names``; with ``out``,
    the report is written there (replay/learn/report.py) and ``files`` lists what was written.
    """
    say = progress or (lambda _msg: None)
    models = list(dict.fromkeys(models))
    bad = [m for m in models if m not in FAMILIES]
    if bad or not models:
        raise ValueError(f"unknown model family {bad[0] if bad else ''!r}; known: {', '.join(FAMILIES)}")
    names = _feature_names(features)
    data, dropped = prepare_table(table, names)
    X = data[list(names)].to_numpy(dtype=float)
    y = encode_labels(data["label"].astype(str).to_numpy())
    caps = {**CV_ROWS, **(cv_rows or {})}
    refit_caps = {**REFIT_ROWS, **(refit_rows or {})}
    which = "quick" if grid == "quick" else "full"
    if grid not in ("quick", "full"):
        raise ValueError(f"grid must be quick or full, not {grid!r}")

    # the rows and folds each family is cross-validated on
    plans: dict[str, dict[str, Any]] = {}
    skipped: dict[str, str] = {}
    for fam in models:
        rows = _subset(len(data), caps.get(fam), seed)
        sub = data.iloc[rows].reset_index(drop=True)
        ok: list[Scheme] = []
        for s in schemes(which):
            why = feasible(s, sub)
            if why:
                skipped[s.name] = why
            else:
                ok.append(s)
        if not ok:
            raise ValueError(
                "no cross-validation scheme can split this table: " + "; ".join(skipped.values())
            )
        plans[fam] = {"rows": rows, "schemes": ok, "folds": [split(s, sub, seed) for s in ok]}
    used_schemes = [s.name for s in plans[models[0]]["schemes"]]

    def score(fam: str, cfgs: list[dict], cols: Sequence[str]) -> list[list[np.ndarray]]:
        plan = plans[fam]
        col_idx = [names.index(c) for c in cols]
        Xs = np.ascontiguousarray(X[plan["rows"]][:, col_idx])
        ys = y[plan["rows"]]
        return _cv(fam, cfgs, seed, tuple(cols), Xs, ys, plan["folds"], n_jobs)

    families: dict[str, Any] = {}
    estimators: dict[str, Any] = {}
    for fam in models:
        cfgs = configs(fam, grid)
        say(f"{fam}: {len(cfgs)} configuration(s) x {len(plans[fam]['schemes'])} CV schemes")
        ys = y[plans[fam]["rows"]]
        all_preds = score(fam, cfgs, names)
        rows = []
        for p, preds in zip(cfgs, all_preds, strict=True):
            accs = [float((pr == ys[te]).mean()) for te, pr in preds]
            rows.append(
                {"params": p, "label": config_label(p), "schemes": accs, "mean": float(np.mean(accs))}
            )
        best_i = int(np.argmax([r["mean"] for r in rows]))  # the first of equal scores
        best, preds = rows[best_i], all_preds[best_i]
        per_class = np.nanmean([_per_class(ys[te], pr) for te, pr in preds], axis=0)
        conf = sum(_confusion(ys[te], pr) for te, pr in preds)
        # refit on the training rows
        refit = _subset(len(data), refit_caps.get(fam), seed)
        est = _refit(fam, best["params"], seed, names, X[refit], y[refit])
        estimators[fam] = est
        info: dict[str, Any] = {
            "name": NAMES[fam],
            "configs": rows,
            "best": best_i,
            "best_params": _jsonable(best["params"]),
            "best_label": best["label"],
            "accuracy": best["mean"],
            "per_class": dict(zip(PATTERNS, [float(v) for v in per_class], strict=True)),
            "confusion": conf.tolist(),
            "cv_rows": len(plans[fam]["rows"]),
            "refit_rows": len(refit),
        }
        if fam in ("rules", "rules-thesis"):
            info["thresholds"] = dict(est.thresholds_)
        if fam == "rf":
            info["importances"] = importances(est, names)
        families[fam] = info
        say(f"{fam}: best {best['label']}: {best['mean']:.3f}")

    red: dict[str, Any] | None = None
    if reduction and features == "all":
        from ..features import FORCE_FEATURE_NAMES

        say("30 -> 15 reduction: the best configurations on the force features")
        red = {
            "features": list(FORCE_FEATURE_NAMES),
            "dropped": [n for n in names if n not in FORCE_FEATURE_NAMES],
        }
        red["models"] = {}
        for fam in models:
            preds = score(fam, [families[fam]["best_params"]], FORCE_FEATURE_NAMES)[0]
            ys = y[plans[fam]["rows"]]
            accs = [float((pr == ys[te]).mean()) for te, pr in preds]
            red["models"][fam] = {
                "schemes": accs,
                "accuracy": float(np.mean(accs)),
                "accuracy_all": families[fam]["accuracy"],
            }

    counts = {p: int((y == k).sum()) for k, p in enumerate(PATTERNS)}
    from .. import __version__

    summary = {
        "format": "hrc-replay-training",
        "version": __version__,
        "seed": seed,
        "grid": grid,
        "features": features,
        "feature_names": list(names),
        "feature_version": _feature_version(),
        "table": {
            "rows": len(data),
            "dropped": dropped,
            "participants": int(data["participant"].nunique()),
            "trials": int(len(np.unique(_trial_ids(data)))),
            "class_rows": counts,
            "digest": table_digest(data, names),
        },
        "schemes": used_schemes,
        "skipped_schemes": skipped,
        "models": list(models),
        "families": families,
        "reduction": red,
    }
    result = {"summary": _jsonable(summary), "estimators": estimators, "feature_names": names}
    if out is not None:
        from .report import write_report

        result["files"] = write_report(result, out)
    return result


def read_table(path: str | Path) -> pd.DataFrame | None:
    """A feature table stored as .parquet or .csv, or None when the file is something else
    (a log in Parquet or CSV form has no ``label`` column and no features)."""
    path = Path(path)
    if path.suffix not in (".parquet", ".csv") or not path.is_file():
        return None
    from ..features import FORCE_FEATURE_NAMES

    df = pd.read_parquet(path) if path.suffix == ".parquet" else pd.read_csv(path, dtype={"label": str})
    if "label" in df.columns and set(FORCE_FEATURE_NAMES) <= set(df.columns):
        df["label"] = df["label"].fillna("").astype(str)
        for c in ("log_id", "participant", "trial", "condition"):
            if c in df.columns:
                df[c] = df[c].fillna("").astype(str)
        return df
    return None


def _log_table(path, per, window_s, rate_hz, labels, annotator) -> pd.DataFrame:
    from ..features import feature_table
    from ..readers import open_log

    path = Path(path)
    log = open_log(path)
    if labels is not None:
        from ..labeling import LabelStore

        log_id = str(log.metadata.get("log_id") or path.stem)
        doc = LabelStore(labels).load(log_id, annotator)
        if doc.version == 0:
            raise ValueError(f"{labels}: no labels of {log_id} by {annotator}")
        segments = doc.segments
    else:  # the ground truth, where the log also holds other annotators' segments
        segments = [s for s in log.segments if s.annotator == "ground-truth"] or None
    return feature_table(log, rate_hz, per, window_s, segments)


def table_from_logs(
    paths: Sequence[str | Path],
    per: str = "window",
    window_s: float = 0.16,
    rate_hz: float = 125.0,
    labels: str | Path | None = None,
    annotator: str = "",
    n_jobs: int = 1,
) -> pd.DataFrame:
    """The feature table of logs (replay.features.feature_table), labelled by each log's
    ground-truth segments, or by ``annotator``'s segments in the label store ``labels``;
    rows in the order of ``paths`` whatever ``n_jobs`` is."""
    if labels is not None and not annotator:
        raise ValueError("--labels needs --annotator (whose labels to use)")
    if not paths:
        raise ValueError("no logs to build a feature table from")
    args = [(p, per, window_s, rate_hz, labels, annotator) for p in paths]
    if n_jobs == 1 or len(args) == 1:
        tables = [_log_table(*a) for a in args]
    else:
        from joblib import Parallel, delayed

        tables = Parallel(n_jobs=n_jobs)(delayed(_log_table)(*a) for a in args)
    return pd.concat(tables, ignore_index=True)


def _trial_ids(data: pd.DataFrame) -> np.ndarray:
    from .cv import trial_groups

    return trial_groups(data)


def _feature_version() -> str:
    from ..features import FEATURE_VERSION

    return FEATURE_VERSION


def _refit(family: str, params: dict, seed: int, names, X, y):
    from sklearn.exceptions import ConvergenceWarning
    from threadpoolctl import threadpool_limits

    with warnings.catch_warnings(), threadpool_limits(1):
        warnings.simplefilter("ignore", ConvergenceWarning)
        return make_estimator(family, params, seed, names).fit(X, y)


def importances(forest: Any, names: Sequence[str]) -> dict[str, Any]:
    """A forest's impurity importances per feature and summed per group (plane, kind, role)."""
    from ..features import feature_groups

    imp = dict(zip(names, [float(v) for v in forest.feature_importances_], strict=True))
    order = {"plane": 0, "kind": 1, "role": 2}
    keys = sorted(feature_groups().items(), key=lambda kv: (order.get(kv[0].split(":")[0], 9), kv[0]))
    groups = {
        g: float(sum(imp[n] for n in members if n in imp)) for g, members in keys if set(members) & set(imp)
    }
    return {"features": imp, "groups": groups}


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, float) and not np.isfinite(x):
        return None
    return x


__all__ = [
    "CV_ROWS",
    "REFIT_ROWS",
    "importances",
    "prepare_table",
    "read_table",
    "table_digest",
    "table_from_logs",
    "train_models",
]
