"""Feature extraction: haptic features of co-manipulation and labelled feature tables."""

from .haptic import (
    FEATURE_NAMES,
    FEATURE_VERSION,
    FORCE_FEATURE_NAMES,
    HapticFeatureExtractor,
    feature_groups,
    haptic_features,
)
from .table import PATTERNS, feature_table, tick_features, tick_labels

__all__ = [
    "FEATURE_NAMES",
    "FEATURE_VERSION",
    "FORCE_FEATURE_NAMES",
    "PATTERNS",
    "HapticFeatureExtractor",
    "feature_groups",
    "feature_table",
    "haptic_features",
    "tick_features",
    "tick_labels",
]
