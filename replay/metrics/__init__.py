"""Registered metrics (pure functions of a ``Run``) and the long results table."""

from .registry import Metric, get_metric, metric, metrics
from .table import COLUMNS, evaluate, metrics_frame, write_metrics

__all__ = [
    "COLUMNS",
    "Metric",
    "evaluate",
    "get_metric",
    "metric",
    "metrics",
    "metrics_frame",
    "write_metrics",
]
