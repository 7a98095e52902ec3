"""Writing tables: Parquet (lossless, the long layout ``tabular`` documents) and CSV (wide).

The Parquet file is one long table, one row per sample: ``stream`` (dictionary-encoded),
``t_ns`` (int64) and ``c0..c{k-1}`` (float64, null where a stream has fewer columns), each
stream's rows contiguous; its key-value metadata ``hrc_replay`` holds the layout version,
each stream's name, columns, units, frame and row count, and the log's events, segments and
metadata as sorted-key JSON. The same log always gives the same bytes. Both writers write
atomically.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

from ..atomic import atomic_path
from ..log import Log
from .table_layout import LAYOUT, LAYOUT_VERSION, METADATA_KEY


def write_parquet(log: Log, path: str | Path) -> None:
    """Write ``log`` losslessly to a Parquet file in the long layout (see the module docstring).

    The same log always gives the same bytes. Raises ``TypeError`` if event data or metadata
    is not JSON data, before anything is written.
    """
    streams = list(log.streams.values())
    sizes = [len(s) for s in streams]
    width = max((len(s.columns) for s in streams), default=0)
    info = {
        "layout": LAYOUT,
        "version": LAYOUT_VERSION,
        "streams": [
            {
                "name": s.name,
                "columns": list(s.columns),
                "units": list(s.units),
                "frame": s.frame,
                "rows": len(s),
            }
            for s in streams
        ],
        "events": [e.to_json() for e in log.events],
        "segments": [g.to_json() for g in log.segments],
        "metadata": dict(log.metadata),
    }
    # sorted keys and no whitespace: the same log gives the same text, hence the same file
    text = json.dumps(info, sort_keys=True, ensure_ascii=False, separators=(",", ":"))

    indices = np.repeat(np.arange(len(streams), dtype=np.int32), sizes)
    columns: dict[str, pa.Array] = {
        "stream": pa.DictionaryArray.from_arrays(
            pa.array(indices, pa.int32()), pa.array([s.name for s in streams], pa.string())
        ),
        "t_ns": pa.array(_concat([s.t_ns for s in streams], np.int64), pa.int64()),
    }
    for j in range(width):
        # a stream without a j-th column has nulls there; its NaN values stay NaN values
        parts = [s.values[:, j] if j < len(s.columns) else np.zeros(len(s)) for s in streams]
        absent = [np.full(len(s), j >= len(s.columns)) for s in streams]
        columns[f"c{j}"] = pa.array(_concat(parts, np.float64), pa.float64(), mask=_concat(absent, bool))
    table = pa.table(columns).replace_schema_metadata({METADATA_KEY: text})

    def write(tmp: Path) -> None:
        # no dictionary for the values: plain encoding keeps every bit and costs nothing in exactness
        pq.write_table(table, tmp, compression="zstd", use_dictionary=["stream"])

    _write_atomically(Path(path), write)


def write_csv(log: Log, path: str | Path) -> None:
    """Write ``log`` as one wide CSV table for spreadsheets (see the module docstring for what
    it does not carry). ``read_table`` reads the streams and values back exactly.

    Raises ``ValueError`` for a column name with a ``:`` (the header could not be split back).
    """
    streams = [s for s in log.streams.values() if s.columns]
    for s in streams:
        for c in s.columns:
            if ":" in c:
                raise ValueError(f"stream {s.name!r}: column {c!r} has a ':', which CSV headers cannot hold")
    # One row per distinct time, or more where a stream has several samples at one time: a
    # time gets as many rows as the stream with most samples there, and the k-th sample of a
    # stream at that time goes to the k-th of them, so nothing overwrites anything.
    sorted_streams = []
    for s in streams:
        order = np.argsort(s.t_ns, kind="stable")
        sorted_streams.append((s, order, s.t_ns[order]))
    times = np.unique(_concat([t for _, _, t in sorted_streams], np.int64))
    rows_per_time = np.ones(len(times), dtype=np.int64)
    placed = []
    for s, order, t in sorted_streams:
        at = np.searchsorted(times, t)
        k = np.arange(len(t)) - np.searchsorted(t, t, side="left")  # earlier samples at the same time
        np.maximum.at(rows_per_time, at, k + 1)
        placed.append((s, order, at, k))
    first_row = np.concatenate([[0], np.cumsum(rows_per_time)[:-1]]).astype(np.int64)
    row_t = np.repeat(times, rows_per_time)
    columns: dict[str, pa.Array] = {"t_ns": pa.array(row_t, pa.int64())}
    for s, order, at, k in placed:
        rows = first_row[at] + k
        absent = np.ones(len(row_t), dtype=bool)
        absent[rows] = False
        for j, c in enumerate(s.columns):
            cell = np.zeros(len(row_t))
            cell[rows] = s.values[order, j]
            columns[f"{s.name}:{c}"] = pa.array(cell, pa.float64(), mask=absent)

    def write(tmp: Path) -> None:
        # pyarrow writes the shortest text that reads back to the same double, nulls as empty cells
        pacsv.write_csv(pa.table(columns), tmp)

    _write_atomically(Path(path), write)


def _concat(parts: list[np.ndarray], dtype: Any) -> np.ndarray:
    return np.concatenate(parts).astype(dtype, copy=False) if parts else np.empty(0, dtype=dtype)


def _write_atomically(target: Path, write: Callable[[Path], None]) -> None:
    """Write through a temporary file beside ``target`` and rename it into place."""
    with atomic_path(target) as tmp:
        write(tmp)
