"""Label segments of logs: label sets, validation and the versioned label store."""

from .schema import DEFAULT_LABEL_SET, Label, LabelSet, Problem, get_label_set, label_sets, validate
from .store import LabelConflict, LabelDoc, LabelStore

__all__ = [
    "DEFAULT_LABEL_SET",
    "Label",
    "LabelConflict",
    "LabelDoc",
    "LabelSet",
    "LabelStore",
    "Problem",
    "get_label_set",
    "label_sets",
    "validate",
]
