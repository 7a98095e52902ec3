"""The hand-over bench section: per scenario the fit's time per log, the hand-over runs against real
time and the replay fidelity beside them, measured on the scenario's own synthesised logs."""

from __future__ import annotations

import math

from replay.bench.handover import _scenarios, scenario_handover_benchmark


def test_every_scenario_offering_a_hand_over_is_benched_and_reaching_is_among_them():
    names = _scenarios()
    assert "reaching" in names
    assert all(s.fit_partner and s.hand_over and s.recorded_pipeline for s in names.values())


def test_the_reaching_figures_are_measured_on_its_logs_and_the_fidelity_is_its_stated_one(tmp_path):
    r = scenario_handover_benchmark("reaching", tmp_path, participants=1, trials=2, repeats=1)
    assert r["logs"] == 2 and r["recorded_pipeline"] == "still"
    assert r["fit_ms_per_log"] > 0 and r["handover_wall_s"] > 0
    # handed over at half of each log: at least half of every log was simulated
    assert r["handover_simulated_s"] > 1.0
    assert math.isclose(
        r["handover_x_realtime"], r["handover_simulated_s"] / r["handover_wall_s"], rel_tol=0.05
    )
    assert r["fidelity"]["stream_rms"]["hand/pose (m)"] < 0.03  # docs/studies/reaching.md
