"""The rule-based pattern classifier: harmony against conflict first, then which conflict.

The rule (the study's, with the thresholds as parameters)::

    WH  if  negotiation_xy > negotiation_wh  and  team_xy > team_wh
    CD  elif  negotiation_xy > negotiation_cd          (forces oblique: a direction conflict)
    CP  else                                           (forces opposed: a parking conflict)

with negotiation efficiency ``(1 + cos∠(F_H, F_R)) / 2`` and team efficiency
``|F_H + F_R| / (|F_H| + |F_R|)`` of the force in the xy plane (see replay/features/haptic.py).
A NaN feature fails every ``>`` test (so it counts as CP).

``fit(X, y)`` derives the three thresholds from the training histograms (``derive=False``
keeps the declared ones). Both features are binned on ``bins`` equal bins over their training
range; from each class's normalised 2-D histogram (negotiation × team) follows, for every
choice of the three thresholds among the bin edges, the share of each class the rule gets
right, and the thresholds taken are those with the best balanced accuracy (the mean of the
three shares, so a small class weighs as much as a large one); of several equally good
choices, the one deepest inside the region they form, then along each threshold the middle
of the equally good run through it (a gap between two histograms gives its middle).
This is ``method="joint"``. ``method="separate"`` instead takes each threshold on its own,
``best_split`` of one feature between two groups (Youden's J: the edge maximising
``P_upper(f > t) - P_lower(f > t)``): negotiation_wh and team_wh with WH against CD and CP,
negotiation_cd with CD against CP. The separate thresholds are simpler to read but ignore
that WH needs both tests: on the study preset's training table (ten CVs) they let most CD
windows pass as WH (CD recall 15 %, total 78 %), the joint ones get CD 45 %, total 80 %.

Two variants (``variant``):

- ``"fitted"`` (this project's): all three thresholds derived from the training histograms as
  above;
- ``"thesis"``: the study's WH test with its published thresholds, negotiation efficiency in xy
  above 0.90 and team efficiency in xy above 0.95 (issue #5), kept as declared; only the CD/CP
  threshold ``negotiation_cd`` is derived (``best_split`` of CD against CP, Youden's J). The
  thesis's rule set reads five features; issue #5 records only these two and their thresholds,
  so the CD/CP step here is ours (the negotiation efficiency, as in the fitted variant), not the
  thesis's, and the other three features are missing.

Before ``fit`` the declared thresholds are used, so ``RuleClassifier().predict_one(x)`` works
as the plain rule. ``predict_one`` is pure Python (a few index look-ups and comparisons), for
the 125 Hz loop. Thresholds go to and from JSON with ``to_json``/``from_json``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin

#: Pattern order everywhere (the contract's; equal to replay.features.PATTERNS, tested).
PATTERNS = ("WH", "CD", "CP")
WH, CD, CP = 0, 1, 2

THRESHOLDS = ("negotiation_wh", "team_wh", "negotiation_cd")
VARIANTS = ("fitted", "thesis")
#: The study's WH thresholds (issue #5): negotiation efficiency xy > 0.90, team efficiency xy > 0.95.
THESIS_WH = {"negotiation_wh": 0.90, "team_wh": 0.95}


def encode_labels(y) -> np.ndarray:
    """Labels as indices into PATTERNS: strings ("WH", ...) or integers (0, 1, 2)."""
    arr = np.asarray(y)
    if arr.dtype.kind in "iu":
        out = arr.astype(np.int64)
    else:
        index = {p: i for i, p in enumerate(PATTERNS)}
        bad = sorted({str(v) for v in arr.tolist()} - set(index))
        if bad:
            raise ValueError(f"labels must be one of {', '.join(PATTERNS)}, not {bad[0]!r}")
        out = np.array([index[str(v)] for v in arr.tolist()], dtype=np.int64)
    if len(out) and (out.min() < 0 or out.max() >= len(PATTERNS)):
        raise ValueError(f"label indices must lie in 0..{len(PATTERNS) - 1}")
    return out


def best_split(upper, lower, bins: int = 100) -> float:
    """The threshold t that best separates two samples' histograms: ``upper`` above, ``lower``
    below (max of P_upper(f > t) - P_lower(f > t) over the bin edges; see the module text)."""
    u = np.asarray(upper, float)
    lo = np.asarray(lower, float)
    u, lo = u[np.isfinite(u)], lo[np.isfinite(lo)]
    if not len(u) or not len(lo):
        raise ValueError("best_split needs samples of both groups")
    both = np.concatenate([u, lo])
    a, b = float(both.min()), float(both.max())
    if a == b:
        return a
    edges = np.linspace(a, b, int(bins) + 1)
    hu = np.histogram(u, edges)[0] / len(u)
    hl = np.histogram(lo, edges)[0] / len(lo)
    # share above edge k (k = 0..bins): the mass in the bins after it
    above_u = np.concatenate([[1.0], 1.0 - np.cumsum(hu)])
    above_l = np.concatenate([[1.0], 1.0 - np.cumsum(hl)])
    j = np.round(above_u - above_l, 12)  # rounding: equal separations compare equal
    best = np.flatnonzero(j == j.max())
    run_end = best[0]
    while run_end + 1 < len(j) and j[run_end + 1] == j[best[0]]:
        run_end += 1
    return float((edges[best[0]] + edges[run_end]) / 2.0)


def joint_thresholds(neg, team, y, bins: int = 100) -> dict[str, float]:
    """The three thresholds with the best balanced accuracy of the rule on the training
    histograms (``method="joint"``, see the module text). Classes without rows are left out of
    the mean; a class present alone gives the rule nothing to separate (all edges tie)."""
    neg, team, y = np.asarray(neg, float), np.asarray(team, float), np.asarray(y)
    ok = np.isfinite(neg) & np.isfinite(team)
    neg, team, y = neg[ok], team[ok], y[ok]
    if not len(y):
        raise ValueError("joint_thresholds needs rows with both features")

    def edges(v):
        lo, hi = float(v.min()), float(v.max())
        return np.linspace(lo, hi if hi > lo else lo + 1.0, int(bins) + 1)

    en, et = edges(neg), edges(team)
    nb = int(bins)
    # U[k, a, b]: class k's share with negotiation in bins >= a and team in bins >= b
    U = np.zeros((len(PATTERNS), nb + 1, nb + 1))
    present = []
    for k in range(len(PATTERNS)):
        m = y == k
        if not m.any():
            continue
        present.append(k)
        h = np.histogram2d(neg[m], team[m], [en, et])[0] / m.sum()
        U[k, :nb, :nb] = h[::-1, ::-1].cumsum(0).cumsum(1)[::-1, ::-1]
    G = U[:, :, 0]  # share with negotiation in bins >= c
    idx = np.arange(nb + 1)
    top = np.maximum.outer(idx, idx)  # (a, c) -> max(a, c): WH and negotiation above c
    # shares right, as arrays over (a, b, c)
    right = {
        WH: np.broadcast_to(U[WH][:, :, None], (nb + 1,) * 3),
        CD: G[CD][None, None, :] - U[CD][top].transpose(0, 2, 1),
        CP: (1.0 - G[CP])[None, None, :] - (U[CP][:, :, None] - U[CP][top].transpose(0, 2, 1)),
    }
    score = np.round(sum(right[k] for k in present) / len(present), 12)
    # of all the best choices, the one deepest inside their region (farthest, in edges along
    # any axis, from a worse choice or the histograms' range): the middle of a gap
    from scipy.ndimage import distance_transform_cdt

    best_set = np.pad(score == score.max(), 1, constant_values=False)
    depth = distance_transform_cdt(best_set, metric="chessboard")[1:-1, 1:-1, 1:-1]
    point = [int(v) for v in np.unravel_index(int(np.argmax(depth)), depth.shape)]
    inside = best_set[1:-1, 1:-1, 1:-1]
    values = []
    for axis, e in enumerate((en, et, en)):  # then the middle of the best run along each axis
        line = np.moveaxis(inside, axis, 0)[(slice(None), *[point[i] for i in range(3) if i != axis])]
        lo = hi = point[axis]
        while lo > 0 and line[lo - 1]:
            lo -= 1
        while hi < nb and line[hi + 1]:
            hi += 1
        values.append(float((e[lo] + e[hi]) / 2))
    return dict(zip(THRESHOLDS, values, strict=True))


class RuleClassifier(ClassifierMixin, BaseEstimator):
    """WH / CD / CP by thresholds on the xy-plane force negotiation and team efficiencies.

    ``feature_names``: the columns of X, in order (default: replay.features.FEATURE_NAMES; the
    force-only 15 work as well, since the rule reads force features only).
    """

    def __init__(
        self,
        negotiation_wh: float = 0.90,
        team_wh: float = 0.95,
        negotiation_cd: float = 0.40,
        negotiation_feature: str = "force_xy_negotiation",
        team_feature: str = "force_xy_team",
        feature_names: tuple[str, ...] | None = None,
        derive: bool = True,
        method: str = "joint",
        bins: int = 100,
        variant: str = "fitted",
    ) -> None:
        self.negotiation_wh = negotiation_wh
        self.team_wh = team_wh
        self.negotiation_cd = negotiation_cd
        self.negotiation_feature = negotiation_feature
        self.team_feature = team_feature
        self.feature_names = feature_names
        self.derive = derive
        self.method = method
        self.bins = bins
        self.variant = variant

    # -- columns and thresholds ------------------------------------------------------------
    def _names(self) -> tuple[str, ...]:
        if self.feature_names is not None:
            return tuple(self.feature_names)
        from ..features.haptic import FEATURE_NAMES

        return tuple(FEATURE_NAMES)

    def _columns(self) -> tuple[int, int]:
        names = self._names()
        cols = []
        for f in (self.negotiation_feature, self.team_feature):
            if f not in names:
                raise ValueError(f"RuleClassifier needs the feature {f!r}, which X does not have")
            cols.append(names.index(f))
        return cols[0], cols[1]

    def _rule(self) -> tuple[int, int, float, float, float]:
        """(negotiation column, team column, the three thresholds): fitted, else declared."""
        if hasattr(self, "thresholds_"):
            th = self.thresholds_
            return (*self.columns_, th["negotiation_wh"], th["team_wh"], th["negotiation_cd"])
        i, j = self._columns()
        return i, j, float(self.negotiation_wh), float(self.team_wh), float(self.negotiation_cd)

    # -- estimator API ---------------------------------------------------------------------
    def fit(self, X, y) -> RuleClassifier:
        X = self._matrix(X)
        yi = encode_labels(y)
        if len(X) != len(yi):
            raise ValueError(f"X has {len(X)} rows but y has {len(yi)}")
        self.columns_ = self._columns()
        self.classes_ = np.arange(len(PATTERNS))
        self.n_features_in_ = X.shape[1]
        i, j = self.columns_
        th = {k: float(getattr(self, k)) for k in THRESHOLDS}
        if self.variant not in VARIANTS:
            raise ValueError(f"variant must be one of {', '.join(VARIANTS)}, not {self.variant!r}")
        if self.variant == "thesis":
            th.update(THESIS_WH)  # published, never derived
            cd, cp = yi == CD, yi == CP
            if self.derive and cd.any() and cp.any():
                th["negotiation_cd"] = best_split(X[cd, i], X[cp, i], self.bins)
        elif self.derive and self.method == "joint":
            th = joint_thresholds(X[:, i], X[:, j], yi, self.bins)
        elif self.derive and self.method == "separate":
            wh = yi == WH
            if wh.any() and (~wh).any():
                th["negotiation_wh"] = best_split(X[wh, i], X[~wh, i], self.bins)
                th["team_wh"] = best_split(X[wh, j], X[~wh, j], self.bins)
            cd, cp = yi == CD, yi == CP
            if cd.any() and cp.any():
                th["negotiation_cd"] = best_split(X[cd, i], X[cp, i], self.bins)
        elif self.derive:
            raise ValueError(f"method must be joint or separate, not {self.method!r}")
        self.thresholds_ = th
        return self

    def _matrix(self, X) -> np.ndarray:
        if hasattr(X, "columns"):  # a DataFrame: take our columns, in our order
            names = list(self._names())
            missing = [n for n in names if n not in X.columns]
            if missing:
                raise ValueError(f"the table lacks the feature {missing[0]!r}")
            X = X[names]
        X = np.asarray(X, dtype=float)
        if X.ndim != 2:
            raise ValueError(f"X must be 2-D, not of shape {X.shape}")
        return X

    def predict(self, X) -> np.ndarray:
        X = self._matrix(X)
        i, j, a, b, c = self._rule()
        wh = (X[:, i] > a) & (X[:, j] > b)
        return np.where(wh, WH, np.where(X[:, i] > c, CD, CP)).astype(np.int64)

    def predict_one(self, x) -> int:
        """One sample (a sequence in the columns' order) -> index into PATTERNS."""
        i, j, a, b, c = self._rule()
        n = float(x[i])
        if n > a and float(x[j]) > b:
            return WH
        return CD if n > c else CP

    # -- JSON ------------------------------------------------------------------------------
    def to_json(self) -> dict[str, Any]:
        params = self.get_params()
        params["feature_names"] = None if self.feature_names is None else list(self.feature_names)
        d: dict[str, Any] = {"kind": "RuleClassifier", "params": params}
        if hasattr(self, "thresholds_"):
            d["thresholds"] = dict(self.thresholds_)
        return d

    @staticmethod
    def from_json(d: dict[str, Any]) -> RuleClassifier:
        if d.get("kind") != "RuleClassifier":
            raise ValueError(f"not a RuleClassifier's JSON (kind {d.get('kind')!r})")
        params = dict(d["params"])
        if params.get("feature_names") is not None:
            params["feature_names"] = tuple(params["feature_names"])
        clf = RuleClassifier(**params)
        if "thresholds" in d:
            clf.columns_ = clf._columns()
            clf.classes_ = np.arange(len(PATTERNS))
            clf.n_features_in_ = len(clf._names())
            clf.thresholds_ = {k: float(d["thresholds"][k]) for k in THRESHOLDS}
        return clf

    def save_json(self, path: str | Path) -> Path:
        from ..atomic import write_text_atomic

        path = Path(path)
        write_text_atomic(path, json.dumps(self.to_json(), indent=2, sort_keys=True) + "\n")
        return path

    @staticmethod
    def load_json(path: str | Path) -> RuleClassifier:
        path = Path(path)
        try:
            d = json.loads(path.read_text())
            return RuleClassifier.from_json(d)
        except (ValueError, KeyError, TypeError) as exc:
            raise ValueError(f"{path}: not a rule classifier's thresholds ({exc})") from None


__all__ = ["PATTERNS", "RuleClassifier", "best_split", "encode_labels", "joint_thresholds"]
