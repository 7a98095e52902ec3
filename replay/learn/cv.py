"""The study's ten cross-validations, and the score: the mean accuracy over all ten.

- K-fold with K = 4, 5, 6 and 8 (``KFold``, shuffled with the run's seed): windows of one trial
  land on both sides, so these are the optimistic ones; every row is tested once.
- subject-wise with N = 4, 5 and 6: the classifier is trained on N participants and tested on
  all the others (issue #5/#17: N is the size of the *training* subset, not a fold count). No
  participant is ever on both sides: the test of a classifier for a new person.
- trial-wise with T = 22, 24 and 26: trained on T of the trial numbers (the same T trials of
  every participant; in the study's design each participant has 32) and tested on the other
  trials. No trial is on both sides.

Which N participants (T trials) are drawn is not fixed by the study; a subset scheme draws
``REPEATS`` seeded subsets (``numpy.random.default_rng([seed, scheme index, draw])``) and pools
their test predictions, so one lucky draw does not decide the score. A subset scheme needs at
least one group more than its training size (something to test on).

``quick`` uses one of each kind: K-fold 5, subject-wise 4 and trial-wise 22. A scheme's
accuracy is that of all its test predictions pooled (over folds or draws); the score of a
configuration is the mean of the schemes' accuracies.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from sklearn.model_selection import KFold

#: Seeded draws of the training subset per subject-wise or trial-wise scheme.
REPEATS = 3


@dataclass(frozen=True)
class Scheme:
    """One cross-validation: ``kind`` "kfold" (``size`` = K folds), "subject" (``size`` =
    participants to train on) or "trial" (``size`` = trial numbers to train on)."""

    name: str
    kind: str
    size: int

    @property
    def n_splits(self) -> int:
        """Folds (K-fold) or draws (a training-subset scheme)."""
        return self.size if self.kind == "kfold" else REPEATS


SCHEMES = (
    *(Scheme(f"kfold-{k}", "kfold", k) for k in (4, 5, 6, 8)),
    *(Scheme(f"subject-{k}", "subject", k) for k in (4, 5, 6)),
    *(Scheme(f"trial-{k}", "trial", k) for k in (22, 24, 26)),
)
QUICK_SCHEMES = ("kfold-5", "subject-4", "trial-22")


def schemes(which: str = "full") -> tuple[Scheme, ...]:
    if which == "full":
        return SCHEMES
    if which == "quick":
        return tuple(s for s in SCHEMES if s.name in QUICK_SCHEMES)
    raise ValueError(f"the CV schemes are full or quick, not {which!r}")


def trial_groups(table: pd.DataFrame) -> np.ndarray:
    """One group per recorded trial: the log id, else participant and trial together."""
    if "log_id" in table.columns and (table["log_id"].astype(str) != "").all():
        return table["log_id"].astype(str).to_numpy()
    return (table["participant"].astype(str) + "/" + table["trial"].astype(str)).to_numpy()


def trial_numbers(table: pd.DataFrame) -> np.ndarray:
    """The trial number of each row (shared by all participants), else the recorded trial."""
    if "trial" in table.columns and (table["trial"].astype(str) != "").all():
        return table["trial"].astype(str).to_numpy()
    return trial_groups(table)


def groups_for(scheme: Scheme, table: pd.DataFrame) -> np.ndarray | None:
    if scheme.kind == "subject":
        return table["participant"].astype(str).to_numpy()
    if scheme.kind == "trial":
        return trial_numbers(table)
    return None


def feasible(scheme: Scheme, table: pd.DataFrame) -> str | None:
    """Why the scheme cannot split this table (too few rows or groups), or None."""
    groups = groups_for(scheme, table)
    n = len(table) if groups is None else len(np.unique(groups))
    what = {"kfold": "rows", "subject": "participants", "trial": "trial numbers"}[scheme.kind]
    need = scheme.size if scheme.kind == "kfold" else scheme.size + 1
    if n < need:
        return f"{scheme.name} needs at least {need} {what}, the table has {n}"
    return None


def split(scheme: Scheme, table: pd.DataFrame, seed: int = 0) -> list[tuple[np.ndarray, np.ndarray]]:
    """The (train, test) row indices of each fold (K-fold) or draw (training subsets)."""
    why = feasible(scheme, table)
    if why:
        raise ValueError(why)
    if scheme.kind == "kfold":
        idx = np.zeros((len(table), 1))
        return list(KFold(n_splits=scheme.size, shuffle=True, random_state=seed).split(idx))
    groups = groups_for(scheme, table)
    names = np.unique(groups)  # sorted: the draw does not depend on the rows' order
    index = SCHEMES.index(scheme) if scheme in SCHEMES else 0
    out = []
    for draw in range(REPEATS):
        rng = np.random.default_rng([int(seed), index, draw])
        train_groups = rng.choice(names, size=scheme.size, replace=False)
        on = np.isin(groups, train_groups)
        out.append((np.flatnonzero(on), np.flatnonzero(~on)))
    return out


__all__ = [
    "QUICK_SCHEMES", "REPEATS", "SCHEMES", "Scheme", "feasible", "groups_for", "schemes", "split",
    "trial_groups", "trial_numbers",
]  # fmt: skip
