"""Model files: a trained classifier with the feature definitions it was trained on.

A model file (``.skops``) holds a bundle: the estimator, the names of its input features (in
column order), the ``FEATURE_VERSION`` of replay.features it was trained with and free
metadata (configuration, CV score, training set). It is written with ``skops.io``, never
pickle, and loaded only when every type in it is one of ``TRUSTED`` (listed here, by name);
loading refuses a file whose feature version or feature list differs from the ones asked for,
naming the file, since a model fed features defined differently answers nonsense silently.

skops names the arrays in its zip after Python object ids and stamps the zip entries with the
time, so the same model would give different bytes on every save; ``save_model`` renumbers the
ids in order of appearance and writes the entries with a fixed date, uncompressed, so the same
model gives the same bytes.

``ModelBundle.predict_one(x)`` is the single-sample path of the closed loop (125 Hz). For a
random forest the trees are compiled once into flat arrays (child, feature, threshold, leaf
class shares of all trees, concatenated) and from those into one generated Python function of
nested comparisons, which gives the same answer as ``RandomForestClassifier.predict`` (the same
float32 comparison, the same sum of the trees' class shares in the same order, the same
first-maximum rule; tested on thousands of samples) at about a fiftieth of its per-call cost
(about 18 µs for 50 trees of depth 10). Other estimators are asked for one row.
"""

from __future__ import annotations

import io
import json
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .rules import PATTERNS, RuleClassifier

FORMAT = "hrc-replay-model"
FORMAT_VERSION = 1

#: Every type a model file may hold beyond the ones skops trusts by itself (builtins, numpy
#: arrays, scikit-learn's estimators): what our estimators keep after fitting.
TRUSTED = [
    "replay.learn.rules.RuleClassifier",
    "sklearn.tree._tree.Tree",
    "sklearn.neural_network._stochastic_optimizers.AdamOptimizer",
    "sklearn.neural_network._stochastic_optimizers.SGDOptimizer",
]


def current_feature_version() -> str:
    from ..features.haptic import FEATURE_VERSION

    return FEATURE_VERSION


def current_feature_names() -> tuple[str, ...]:
    from ..features.haptic import FEATURE_NAMES

    return tuple(FEATURE_NAMES)


# -- writing ------------------------------------------------------------------------------------
def _canonical_zip(data: bytes) -> bytes:
    """skops bytes with object ids renumbered 0, 1, ... and fixed entry dates (see module text)."""
    src = zipfile.ZipFile(io.BytesIO(data))
    schema = json.loads(src.read("schema.json"))
    ids: dict[int, int] = {}
    files: dict[str, str] = {}

    def walk(node: Any) -> Any:
        if isinstance(node, dict):
            out = {}
            for k, v in node.items():
                if k == "__id__" and isinstance(v, int):
                    out[k] = ids.setdefault(v, len(ids))
                elif k == "file" and isinstance(v, str) and v in src.namelist():
                    out[k] = files.setdefault(v, f"{len(files)}{Path(v).suffix}")
                else:
                    out[k] = walk(v)
            return out
        if isinstance(node, list):
            return [walk(v) for v in node]
        return node

    schema = walk(schema)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_STORED) as dst:
        entries = [("schema.json", json.dumps(schema, indent=2).encode())]
        entries += sorted((new, src.read(old)) for old, new in files.items())
        for name, payload in entries:
            info = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))
            info.external_attr = 0o644 << 16
            dst.writestr(info, payload)
    return buf.getvalue()


def plain_meta(meta: Mapping[str, Any] | None, what: str = "model") -> dict[str, Any]:
    """``meta`` as plain JSON data (sorted keys), or a ValueError naming ``what`` it describes."""
    try:
        return json.loads(json.dumps(dict(meta or {}), sort_keys=True))
    except TypeError as exc:
        raise ValueError(f"{what} metadata must be plain JSON data ({exc})") from None


def save_model(
    path: str | Path,
    estimator: Any,
    feature_names,
    meta: dict[str, Any] | None = None,
    feature_version: str | None = None,
) -> Path:
    """Write ``estimator`` with its feature names and the feature version to ``path`` (.skops)."""
    import skops.io as sio

    path = Path(path)
    names = [str(n) for n in feature_names]
    n_in = getattr(estimator, "n_features_in_", len(names))
    if n_in != len(names):
        raise ValueError(f"the estimator takes {n_in} features but {len(names)} names were given")
    bundle = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "estimator": estimator,
        "feature_names": names,
        "feature_version": feature_version or current_feature_version(),
        "classes": list(PATTERNS),
        "meta": plain_meta(meta),
    }
    from ..atomic import write_atomic

    write_atomic(path, _canonical_zip(sio.dumps(bundle)))  # the old file or the whole new one
    return path


# -- reading ------------------------------------------------------------------------------------
def load_model(
    path: str | Path,
    feature_names=None,
    feature_version: str | None = None,
) -> ModelBundle:
    """Read a model file written by ``save_model``.

    Refuses (``ValueError`` naming the file) a file that is not one, one holding a type outside
    ``TRUSTED``, one trained on another feature version than ``feature_version`` (default:
    replay.features' current one), and one whose features differ from ``feature_names`` (when
    given) or are not all among the current FEATURE_NAMES (when not).
    """
    import skops.io as sio

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such model file")
    try:
        untrusted = sio.get_untrusted_types(file=path)
    except (zipfile.BadZipFile, KeyError, ValueError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path}: not a model file ({exc})") from None
    unknown = sorted(set(untrusted) - set(TRUSTED))
    if unknown:
        raise ValueError(f"{path}: holds types this program does not trust: {', '.join(unknown)}")
    bundle = sio.load(path, trusted=TRUSTED)
    if not isinstance(bundle, dict) or bundle.get("format") != FORMAT:
        raise ValueError(f"{path}: not an hrc-replay model file")
    want_version = feature_version or current_feature_version()
    if bundle["feature_version"] != want_version:
        raise ValueError(
            f"{path}: the model was trained on features of version {bundle['feature_version']!r}, "
            f"but version {want_version!r} is expected; retrain it (replay train)"
        )
    names = tuple(bundle["feature_names"])
    if feature_names is not None:
        if tuple(feature_names) != names:
            raise ValueError(
                f"{path}: the model takes the features {list(names)}, not the {len(tuple(feature_names))} "
                "asked for"
            )
    else:
        unknown = [n for n in names if n not in current_feature_names()]
        if unknown:
            raise ValueError(f"{path}: the model takes features that no longer exist: {', '.join(unknown)}")
    return ModelBundle(bundle["estimator"], names, bundle["feature_version"], bundle["meta"], path)


# -- the fast single-sample path ----------------------------------------------------------------
class CompiledForest:
    """A fitted RandomForestClassifier as flat arrays, for one sample at a time in plain Python.

    All trees' nodes are concatenated; ``left``/``right`` hold absolute node indices (-1 at a
    leaf), ``roots`` each tree's first node and ``value`` each node's class shares.
    """

    def __init__(self, forest: Any) -> None:
        trees = [e.tree_ for e in forest.estimators_]
        n_classes = int(forest.n_classes_)
        offsets = np.cumsum([0] + [t.node_count for t in trees])
        shift = [
            np.where(t.children_left < 0, -1, t.children_left + o)
            for t, o in zip(trees, offsets, strict=False)
        ]
        self.left = np.concatenate(shift).astype(np.int64)
        self.right = np.concatenate(
            [
                np.where(t.children_right < 0, -1, t.children_right + o)
                for t, o in zip(trees, offsets, strict=False)
            ]
        ).astype(np.int64)
        self.feature = np.concatenate([t.feature for t in trees]).astype(np.int64)
        self.threshold = np.concatenate([t.threshold for t in trees]).astype(np.float64)
        self.missing_left = np.concatenate([t.missing_go_to_left for t in trees]).astype(bool)
        self.value = np.concatenate([t.value[:, 0, :n_classes] for t in trees]).astype(np.float64)
        self.roots = offsets[:-1].astype(np.int64)
        self.classes = forest.classes_
        # plain lists: indexing them is several times faster than indexing arrays
        self._l, self._r = self.left.tolist(), self.right.tolist()
        self._f, self._t = self.feature.tolist(), self.threshold.tolist()
        self._m = self.missing_left.tolist()
        self._v = [tuple(row) for row in self.value.tolist()]
        self._roots = self.roots.tolist()
        self._n = n_classes
        self._classes = self.classes.tolist()
        self._code: Any = None  # the generated function, made on first use

    def leaves(self, x) -> list[int]:
        xs = np.asarray(x, dtype=np.float32).tolist()  # trees compare float32 inputs
        left, right, feat, thr, miss = self._l, self._r, self._f, self._t, self._m
        out = []
        for node in self._roots:
            while left[node] >= 0:
                v = xs[feat[node]]
                if v != v:  # NaN: the side the tree learnt for missing values
                    node = left[node] if miss[node] else right[node]
                elif v <= thr[node]:
                    node = left[node]
                else:
                    node = right[node]
            out.append(node)
        return out

    def predict_proba_one(self, x) -> list[float]:
        if self._code is None:
            self._code = self._compile()
        if self._code is not False:
            acc = self._code(np.asarray(x, dtype=np.float32).tolist())
        else:
            acc = [0.0] * self._n
            val = self._v
            for leaf in self.leaves(x):
                row = val[leaf]
                for k in range(self._n):
                    acc[k] += row[k]
        n = len(self._roots)
        return [a / n for a in acc]

    def _compile(self) -> Any:
        """The forest as one generated Python function of the sample (nested ``if``s, one block
        per tree, the class shares added in tree order as ``leaves`` does), several times faster
        than walking the arrays; ``False`` for trees too deep to nest (then the walk is used)."""
        depth = 0

        def emit(node: int, indent: int, d: int) -> None:
            nonlocal depth
            depth = max(depth, d)
            pad = " " * indent
            if self._l[node] < 0:
                lines.extend(f"{pad}a{k} += {v!r}" for k, v in enumerate(self._v[node]))
                return
            f, t = self._f[node], self._t[node]
            # a NaN input goes where the tree learnt to send missing values
            test = f"not (x[{f}] > {t!r})" if self._m[node] else f"x[{f}] <= {t!r}"
            lines.append(f"{pad}if {test}:")
            emit(self._l[node], indent + 1, d + 1)
            lines.append(f"{pad}else:")
            emit(self._r[node], indent + 1, d + 1)

        lines = ["def forest(x):", " " + " = ".join(f"a{k}" for k in range(self._n)) + " = 0.0"]
        for root in self._roots:
            emit(root, 1, 1)
            if depth > 60:
                return False
        lines.append(" return [" + ", ".join(f"a{k}" for k in range(self._n)) + "]")
        scope: dict[str, Any] = {}
        exec(compile("\n".join(lines), "<compiled forest>", "exec"), scope)  # noqa: S102 - our own code
        return scope["forest"]

    def predict_one(self, x):
        p = self.predict_proba_one(x)
        best = 0
        for k in range(1, len(p)):
            if p[k] > p[best]:
                best = k
        return self._classes[best]


def _as_index(label: Any) -> int:
    return PATTERNS.index(label) if isinstance(label, str) else int(label)


@dataclass
class ModelBundle:
    """A loaded model: ``predict`` for blocks, ``predict_one`` for one tick (PATTERNS indices).

    Both take either the model's own features (``feature_names``, in order) or the full
    FEATURE_NAMES vector, from which the model's columns are picked.
    """

    estimator: Any
    feature_names: tuple[str, ...]
    feature_version: str
    meta: dict[str, Any] = field(default_factory=dict)
    path: Path | None = None

    def __post_init__(self) -> None:
        self.feature_names = tuple(self.feature_names)
        full = current_feature_names()
        self._full = len(full)
        self._cols = (
            [full.index(n) for n in self.feature_names] if set(self.feature_names) <= set(full) else None
        )
        self._fast = None
        est = self.estimator
        if type(est).__name__ == "RandomForestClassifier":
            self._fast = CompiledForest(est).predict_one
        elif isinstance(est, RuleClassifier):
            self._fast = est.predict_one

    def _row(self, x) -> Any:
        n = len(x)
        if n == len(self.feature_names):
            return x
        if n == self._full and self._cols is not None:
            return [x[i] for i in self._cols]
        raise ValueError(f"the model takes {len(self.feature_names)} features (or all {self._full}), not {n}")

    def _matrix(self, X) -> np.ndarray:
        if hasattr(X, "columns"):
            missing = [n for n in self.feature_names if n not in X.columns]
            if missing:
                raise ValueError(f"the table lacks the model's feature {missing[0]!r}")
            return X[list(self.feature_names)].to_numpy(dtype=float)
        X = np.atleast_2d(np.asarray(X, dtype=float))
        if X.shape[1] == len(self.feature_names):
            return X
        if X.shape[1] == self._full and self._cols is not None:
            return X[:, self._cols]
        raise ValueError(
            f"the model takes {len(self.feature_names)} features (or all {self._full}), not {X.shape[1]}"
        )

    def predict(self, X) -> np.ndarray:
        out = self.estimator.predict(self._matrix(X))
        return np.array([_as_index(v) for v in out.tolist()], dtype=np.int64)

    def predict_one(self, x) -> int:
        row = self._row(x)
        if self._fast is not None:
            return _as_index(self._fast(row))
        return _as_index(self.estimator.predict(np.asarray(row, dtype=float).reshape(1, -1))[0])


__all__ = ["TRUSTED", "CompiledForest", "ModelBundle", "load_model", "save_model"]
