"""The bench's memory section measures the reading process alone (issue #2's memory target)."""

from __future__ import annotations

import numpy as np
import pytest

from replay.bench import memory_benchmark, summary_lines
from replay.testing.synthetic import comanipulation_like


def test_the_memory_section_reports_the_child_not_the_parent(tmp_path):
    # the bench process has usually grown large by the time this section runs (other sections,
    # torch); a child's ru_maxrss starts from its parent's resident size, so a big parent must
    # not show up in the child's figure
    held = np.ones(48_000_000)  # 366 MiB, touched
    out = memory_benchmark(2 / 60, tmp_path, progress=False)  # two 60 s windows
    assert held.sum() == 48_000_000
    assert out["samples"] > 0
    assert out["windows_peak_rss_mb"] < 250
    assert out["whole_peak_rss_mb"] < 250


def test_the_memory_section_sets_the_whole_read_against_its_arrays(tmp_path):
    out = memory_benchmark(2 / 60, tmp_path, progress=False)
    # the decoded arrays, counted in the child: every stream's times and values, two 60 s windows
    window = comanipulation_like(60.0, seed=0)
    per_window = sum(s.t_ns.nbytes + s.values.nbytes for s in window.streams.values())
    assert out["whole_arrays_mib"] == round(2 * per_window / 2**20, 1)
    assert 0 < out["baseline_rss_mb"] < out["whole_peak_rss_mb"]
    ratio = out["whole_peak_rss_mb"] / out["whole_arrays_mib"]
    assert out["whole_peak_ratio"] == pytest.approx(ratio, rel=0.01)
    above = (out["whole_peak_rss_mb"] - out["baseline_rss_mb"]) / out["whole_arrays_mib"]
    assert out["whole_peak_ratio_above_baseline"] == pytest.approx(above, rel=0.01)
    assert any("decoded arrays" in line for line in summary_lines({"reader": _READER, "memory": out}))


_READER = {
    k: 1
    for k in (
        "messages",
        "repeats",
        "mcap_msgs_per_s",
        "rosbags_msgs_per_s",
        "replay_msgs_per_s",
        "replay_bag_msgs_per_s",
        "speedup_vs_mcap",
        "speedup_vs_rosbags",
        "limit_msgs_per_s",
        "fraction_of_limit",
        "identical_values",
    )
}
