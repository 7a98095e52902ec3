"""The reaching task's label set: the hand at rest, or reaching for one of the three objects."""

from replay.labeling.schema import Label, LabelSet

LABEL_SET = LabelSet(
    "reaching",
    (
        Label("idle", "#7f7f7f", "i", "the hand rests"),
        Label("reach-A", "#1f77b4", "a", "reaching for object A"),
        Label("reach-B", "#9467bd", "b", "reaching for object B"),
        Label("reach-C", "#8c564b", "c", "reaching for object C"),
    ),
)
