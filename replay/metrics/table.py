"""Metric results as one long table, per trial, per label segment or per time window.

Columns: ``log_id, scenario, participant, trial, condition, pipeline, seed, metric, value,
unit`` and, for per-segment and per-window rows, ``segment`` (the label) / ``window`` (its
index) with ``start_s`` and ``end_s`` relative to the log's start.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from ..run import Run
from .registry import Metric, get_metric, metrics

COLUMNS = [
    "log_id",
    "scenario",
    "participant",
    "trial",
    "condition",
    "pipeline",
    "seed",
    "metric",
    "value",
    "unit",
]


def _identity(run: Run) -> dict:
    meta = run.world.metadata
    return {
        "log_id": str(meta.get("log_id", "")),
        "scenario": str(meta.get("scenario", "")),
        "participant": meta.get("participant"),
        "trial": meta.get("trial"),
        "condition": str(meta.get("condition", "")),
        "pipeline": run.config.pipeline,
        "seed": run.config.seed,
    }


def _part(run: Run, start_ns: int, end_ns: int) -> Run:
    return Run(run.config, run.outputs.between(start_ns, end_ns), run.world.between(start_ns, end_ns))


def evaluate(
    run: Run, names: Sequence[str] | None = None, per: str = "trial", window_s: float | None = None
) -> list[dict]:
    """Rows of the long table for one run. ``per`` is ``trial``, ``segment`` or ``window``."""
    chosen: Iterable[Metric] = [get_metric(n) for n in names] if names else metrics().values()
    chosen = list(chosen)
    ident = _identity(run)
    t0 = run.world.start_ns or 0
    parts: list[tuple[dict, Run]]
    if per == "trial":
        parts = [({}, run)]
    elif per == "segment":
        parts = [
            (
                {
                    "segment": s.label,
                    "annotator": s.annotator,
                    "start_s": (s.start_ns - t0) / 1e9,
                    "end_s": (s.end_ns - t0) / 1e9,
                },
                _part(run, s.start_ns, s.end_ns),
            )
            for s in run.world.segments
        ]
    elif per == "window":
        if not window_s or window_s <= 0:
            raise ValueError("per='window' needs a positive window_s")
        step = int(round(window_s * 1e9))
        end = run.world.end_ns or t0
        parts = [
            (
                {"window": i, "start_s": (a - t0) / 1e9, "end_s": (a + step - t0) / 1e9},
                _part(run, a, a + step),
            )
            for i, a in enumerate(range(t0, end + 1, step))
        ]
    else:
        raise ValueError(f"per must be trial, segment or window, not {per!r}")
    rows = []
    for extra, part in parts:
        for m in chosen:
            with np.errstate(all="ignore"):
                value = m(part)
            rows.append({**ident, **extra, "metric": m.name, "value": value, "unit": m.unit})
    return rows


def metrics_frame(rows: Sequence[dict]) -> pd.DataFrame:
    """The long table with its columns in a fixed order (extra columns after ``unit``)."""
    df = pd.DataFrame(list(rows))
    if df.empty:
        return pd.DataFrame(columns=COLUMNS)
    extra = [c for c in df.columns if c not in COLUMNS]
    return df[[c for c in COLUMNS if c in df.columns] + extra]


def write_metrics(rows: Sequence[dict], out_dir: str | Path) -> tuple[Path, Path]:
    """``metrics.parquet`` and ``metrics.csv`` in ``out_dir``, written deterministically and
    atomically (each the old file or the whole new one, never half)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from ..atomic import atomic_path

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    df = metrics_frame(rows)
    table = pa.Table.from_pandas(df, preserve_index=False).replace_schema_metadata(None)
    with atomic_path(out / "metrics.parquet") as tmp:
        pq.write_table(table, tmp)
    with atomic_path(out / "metrics.csv") as tmp:
        df.to_csv(tmp, index=False)
    return out / "metrics.parquet", out / "metrics.csv"
