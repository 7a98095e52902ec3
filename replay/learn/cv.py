"""The study's ten cross-validations, and the score: the mean accuracy over all ten.

- K-fold with K = 4, 5, 6 and 8 (``KFold``, shuffled with the run's seed): windows of one trial
  land on both sides, so these are the optimistic ones;
- subject-wise with 4, 5 and 6 folds (``GroupKFold`` with the participant as the group): no
  participant is ever on both sides, the test of a classifier for a new person;
- trial-wise with 22, 24 and 26 folds (``GroupKFold`` with the trial as the group, a trial
  being one recorded trial of one participant, the table's ``log_id``): no trial on both sides.

``quick`` uses one of each kind: K-fold 5, subject-wise 4 and trial-wise 22. Each scheme's
test folds cover every row once, so its accuracy is that of its out-of-fold predictions
(pooled over its folds); the score of a configuration is the mean of the schemes' accuracies.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from sklearn.model_selection import GroupKFold, KFold


@dataclass(frozen=True)
class Scheme:
    name: str
    kind: str  # "kfold", "subject" or "trial"
    n_splits: int

    def splitter(self, seed: int = 0):
        if self.kind == "kfold":
            return KFold(n_splits=self.n_splits, shuffle=True, random_state=seed)
        return GroupKFold(n_splits=self.n_splits)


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


def groups_for(scheme: Scheme, table: pd.DataFrame) -> np.ndarray | None:
    if scheme.kind == "subject":
        return table["participant"].astype(str).to_numpy()
    if scheme.kind == "trial":
        return trial_groups(table)
    return None


def feasible(scheme: Scheme, table: pd.DataFrame) -> str | None:
    """Why the scheme cannot split this table (too few rows or groups), or None."""
    groups = groups_for(scheme, table)
    n = len(table) if groups is None else len(np.unique(groups))
    what = {"kfold": "rows", "subject": "participants", "trial": "trials"}[scheme.kind]
    if n < scheme.n_splits:
        return f"{scheme.name} needs at least {scheme.n_splits} {what}, the table has {n}"
    return None


def split(scheme: Scheme, table: pd.DataFrame, seed: int = 0) -> list[tuple[np.ndarray, np.ndarray]]:
    """The (train, test) row indices of each fold."""
    why = feasible(scheme, table)
    if why:
        raise ValueError(why)
    groups = groups_for(scheme, table)
    idx = np.zeros((len(table), 1))
    return [(tr, te) for tr, te in scheme.splitter(seed).split(idx, groups=groups)]


__all__ = ["QUICK_SCHEMES", "SCHEMES", "Scheme", "feasible", "groups_for", "schemes", "split", "trial_groups"]
