"""Reading the label channel, ``/hrc_replay/labels``: JSON messages, one label segment each.

The channel's format (its schema, writing it from the label store, label documents) belongs to
``replay.labeling.label_channel``; a reader only turns its messages into ``Segment``s with their
flags, as it turns every other topic into streams.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any

from ..log import Segment
from .raw import RawBatch

LABEL_TOPIC = "/hrc_replay/labels"


def _segment(msg: Any, where: str) -> tuple[Segment, bool, dict]:
    if not isinstance(msg, dict):
        raise ValueError(f"{where}: not a JSON object")
    try:
        seg = Segment.from_json(msg)
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{where}: not a label segment ({exc!r})") from None
    return seg, bool(msg.get("suggested", False)), msg


@dataclass
class LabelMessages:
    """The label channel's messages as a reader meets them: each a ``Segment``, its suggested flag
    and the whole message (``version``, ``label_set``); ``segments()`` at the end."""

    messages: list[tuple[Segment, bool, dict]] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)

    def add(self, batch: RawBatch) -> None:
        for i in range(len(batch)):
            where = f"{LABEL_TOPIC}: message at log time {int(batch.log_time[i])} ns"
            try:
                self.messages.append(_segment(json.loads(batch.payload(i)), where))
            except (ValueError, UnicodeDecodeError) as exc:  # JSONDecodeError is a ValueError
                self.warnings.append(f"{where} was ignored: {exc}")

    def segments(self) -> list[Segment]:
        return [s for s, _, _ in self.messages]
