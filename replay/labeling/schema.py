"""Label sets: the labels an annotator may use for a scenario, with colours and hotkeys."""

from __future__ import annotations

from dataclasses import dataclass

from ..log import Segment
from ..plugins import Registry, instance_of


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


#: the label set of a log whose scenario has none of its own (the co-manipulation study's
#: interaction patterns: labelling began there, and label stores written since name it)
DEFAULT_LABEL_SET = "comanipulation"


#: ours are the studies' entry points (pyproject.toml), as an outside package's would be
LABEL_SET_REGISTRY: Registry[LabelSet] = Registry("label_sets", "label set", None, instance_of(LabelSet))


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
