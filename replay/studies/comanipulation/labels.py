"""The co-manipulation study's label set: its three interaction patterns."""

from replay.labeling.schema import Label, LabelSet

#: working in harmony, conflict in target direction, conflict in parking location
LABEL_SET = LabelSet(
    "comanipulation",
    (
        Label("WH", "#2ca02c", "h", "working in harmony"),
        Label("CD", "#d62728", "d", "conflict in target direction"),
        Label("CP", "#ff7f0e", "p", "conflict in parking location"),
    ),
)
