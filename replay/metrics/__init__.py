"""Registered metrics (pure functions of a ``Run``) and the long results table."""

from .registry import REGISTRY, Metric, get_metric, metric, metrics, select_metrics
from .table import COLUMNS, evaluate, metrics_frame, write_metrics

__all__ = [
    "COLUMNS",
    "REGISTRY",
    "Metric",
    "evaluate",
    "get_metric",
    "metric",
    "metrics",
    "metrics_frame",
    "select_metrics",
    "write_metrics",
]
