"""Comparison reports from stored result tables: tables, figures, statistics, provenance."""

from .compare import build_report, find_logs, run_comparison
from .presets import PRESETS, run_preset

__all__ = ["PRESETS", "build_report", "find_logs", "run_comparison", "run_preset"]
