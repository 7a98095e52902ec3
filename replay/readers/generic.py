"""The generic decoding path: whole message objects -> the same columns as the bulk path.

Used where ``columnar`` cannot decode a batch in bulk (sequences whose length changes
between messages, big-endian CDR, JSON payloads). Each message (a rosbags message object
or a JSON dict) is walked once; numeric leaves become columns, strings become
``ListStrings``. A sequence of sub-messages whose length changes (a tf message with one
transform, then two) is padded: element ``i`` gets a boolean ``<path>[i]._present``
column and NaN where it is absent. A sequence of numbers whose length changes cannot be
a column and is left out.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass
class ListStrings:
    """Strings already decoded, with the interface of ``columnar.StringColumn``."""

    values: list[str]

    def __len__(self) -> int:
        return len(self.values)

    def item(self, i: int) -> str:
        return self.values[i]

    def tolist(self) -> list[str]:
        return list(self.values)

    def is_constant(self) -> bool:
        return len(set(self.values)) <= 1


def _fields(msg: Any) -> list[tuple[str, Any]]:
    if isinstance(msg, dict):
        return list(msg.items())
    slots = getattr(msg, "__dataclass_fields__", None)
    if slots is None:
        return []
    return [(k, getattr(msg, k)) for k in slots if not k.startswith("__")]


def _is_message(v: Any) -> bool:
    return isinstance(v, dict) or hasattr(v, "__dataclass_fields__")


def _leaves(msg: Any, prefix: str, out: dict[str, Any]) -> None:
    for name, value in _fields(msg):
        path = prefix + name
        if _is_message(value):
            _leaves(value, path + ".", out)
        elif isinstance(value, str):
            out[path] = value
        elif isinstance(value, bool | int | float | np.number | np.bool_):
            out[path] = float(value)
        elif isinstance(value, np.ndarray) and value.dtype.kind in "biuf":
            out[path] = np.asarray(value, dtype=np.float64).reshape(-1)
        elif isinstance(value, list | tuple | np.ndarray):
            items = list(value)
            if items and all(_is_message(x) for x in items):
                for i, x in enumerate(items):
                    out[f"{path}[{i}]._present"] = 1.0
                    _leaves(x, f"{path}[{i}].", out)
            elif items and all(isinstance(x, str) for x in items):
                for i, x in enumerate(items):
                    out[f"{path}[{i}]"] = x
            elif all(isinstance(x, bool | int | float) for x in items):
                out[path] = np.asarray(items, dtype=np.float64)


def flatten_messages(msgs: Sequence[Any]) -> dict[str, Any]:
    """Columns (field path -> (N,) / (N, k) float64 array or ``ListStrings``) of a message batch."""
    rows = []
    for msg in msgs:
        leaf: dict[str, Any] = {}
        _leaves(msg, "", leaf)
        rows.append(leaf)
    paths: dict[str, None] = {}
    for row in rows:
        paths.update(dict.fromkeys(row))
    n = len(rows)
    out: dict[str, Any] = {}
    for path in paths:
        present = [row.get(path) for row in rows]
        sample = next(v for v in present if v is not None)
        if isinstance(sample, str):
            out[path] = ListStrings(["" if v is None else v for v in present])
        elif isinstance(sample, np.ndarray):
            lengths = {len(v) for v in present if v is not None}
            if len(lengths) == 1 and all(v is not None for v in present):
                out[path] = np.stack(present) if n else np.empty((0, lengths.pop()))
        elif path.endswith("._present"):
            out[path] = np.array([v is not None for v in present])
        else:
            out[path] = np.array([np.nan if v is None else v for v in present], dtype=np.float64)
    return out
