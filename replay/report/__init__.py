"""Comparison reports from stored result tables: tables, figures, statistics, provenance."""

from .compare import build_report, find_logs, run_comparison

__all__ = ["build_report", "find_logs", "run_comparison"]
