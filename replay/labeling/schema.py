"""Label sets: the labels an annotator may use for a scenario, with colours and hotkeys."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from ..log import Segment
from ..plugins import PluginError, Registry


@dataclass(frozen=True)
class Label:
    name: str
    colour: str  # CSS colour, e.g. "#1f77b4"
    hotkey: str  # one key
    description: str = ""


@dataclass(frozen=True)
class LabelSet:
    name: str
    labels: tuple[Label, ...]

    def __post_init__(self) -> None:
        for what, values in (
            ("name", [lb.name for lb in self.labels]),
            ("hotkey", [lb.hotkey for lb in self.labels]),
        ):
            dup = sorted({v for v in values if values.count(v) > 1})
            if dup:
                raise ValueError(f"label set {self.name!r}: {what} {dup[0]!r} is used twice")

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(lb.name for lb in self.labels)

    def to_json(self) -> dict:
        return {"name": self.name, "labels": [lb.__dict__ for lb in self.labels]}

    @staticmethod
    def from_json(d: dict) -> LabelSet:
        return LabelSet(d["name"], tuple(Label(**lb) for lb in d["labels"]))


LABEL_SETS = {
    s.name: s
    for s in (
        # co-manipulation interaction patterns: working in harmony, conflict in target direction,
        # conflict in parking location
        LabelSet(
            "comanipulation",
            (
                Label("WH", "#2ca02c", "h", "working in harmony"),
                Label("CD", "#d62728", "d", "conflict in target direction"),
                Label("CP", "#ff7f0e", "p", "conflict in parking location"),
            ),
        ),
        LabelSet(
            "reaching",
            (
                Label("idle", "#7f7f7f", "i", "the hand rests"),
                Label("reach-A", "#1f77b4", "a", "reaching for object A"),
                Label("reach-B", "#9467bd", "b", "reaching for object B"),
                Label("reach-C", "#8c564b", "c", "reaching for object C"),
            ),
        ),
    )
}


def _adapt_label_set(name: str, obj: Any) -> LabelSet:
    if isinstance(obj, LabelSet):
        return obj
    raise PluginError(
        f"{name}: a label-set spec names a replay.labeling.LabelSet, not a {type(obj).__name__}"
    )


def _load_builtin_label_sets() -> None:
    for ls in LABEL_SETS.values():
        LABEL_SET_REGISTRY.add(ls.name, ls)


LABEL_SET_REGISTRY: Registry[LabelSet] = Registry(
    "label_sets", "label set", _load_builtin_label_sets, _adapt_label_set
)


def label_sets() -> dict[str, LabelSet]:
    """Every known label set by name: ours and those of plugins (group ``hrc_replay.label_sets``)."""
    return LABEL_SET_REGISTRY.items()


def get_label_set(name: str) -> LabelSet:
    """A label set by name or spec; an unknown one lists the known ones."""
    return LABEL_SET_REGISTRY.get(name)


@dataclass(frozen=True)
class Problem:
    """One thing wrong with a segment: which segment (its index and value) and why."""

    index: int
    segment: Segment
    reason: str

    def __str__(self) -> str:
        s = self.segment
        return f"segment {self.index} ({s.label} {s.start_ns}..{s.end_ns} ns): {self.reason}"


def validate(
    segments: list[Segment],
    label_set: LabelSet | None = None,
    start_ns: int | None = None,
    end_ns: int | None = None,
) -> list[Problem]:
    """Empty or reversed segments, unknown labels, segments outside the log, and overlaps
    between one annotator's segments."""
    problems = []
    for i, s in enumerate(segments):
        if s.end_ns <= s.start_ns:
            problems.append(Problem(i, s, "ends before it starts"))
        if label_set is not None and s.label not in label_set.names:
            problems.append(Problem(i, s, f"label {s.label!r} is not in the label set {label_set.name!r}"))
        if start_ns is not None and s.start_ns < start_ns or end_ns is not None and s.end_ns > end_ns:
            problems.append(Problem(i, s, "lies (partly) outside the log"))
    order = sorted(range(len(segments)), key=lambda i: (segments[i].annotator, segments[i].start_ns))
    for a, b in zip(order, order[1:], strict=False):
        sa, sb = segments[a], segments[b]
        if sa.annotator == sb.annotator and sb.start_ns < sa.end_ns:
            problems.append(Problem(b, sb, f"overlaps segment {a} of the same annotator"))
    return problems
