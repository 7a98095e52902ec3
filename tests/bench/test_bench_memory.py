"""The bench's memory section measures the reading process alone (issue #2's memory target)."""

from __future__ import annotations

import numpy as np

from replay.bench import memory_benchmark


def test_the_memory_section_reports_the_child_not_the_parent(tmp_path):
    # the bench process has usually grown large by the time this section runs (other sections,
    # torch); a child's ru_maxrss starts from its parent's resident size, so a big parent must
    # not show up in the child's figure
    held = np.ones(48_000_000)  # 366 MiB, touched
    out = memory_benchmark(2 / 60, tmp_path, progress=False)  # two 60 s windows
    assert held.sum() == 48_000_000
    assert out["samples"] > 0
    assert out["windows_peak_rss_mb"] < 250
    assert out["windows_peak_rss_mb"] <= out["whole_peak_rss_mb"]
