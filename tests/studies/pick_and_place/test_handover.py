"""The pick-and-place person fitted to recordings, and a recording continued in closed loop.

Parameter recovery on synthesised trials whose true style is known (``participant_style``),
replay fidelity (re-simulating a log from 0 s with the controller that drove it, with the
scenario's own person and with the fitted one), and a hand-over mid-trial. The tolerances are
those docs/studies/pick-and-place.md states."""

from __future__ import annotations

import math
import statistics

import numpy as np
import pytest
from scipy.stats import binomtest

from replay.fidelity import replay_fidelity, stream_error
from replay.handover import HAND_OVER_EVENT, run_hand_over
from replay.log import Log
from replay.partner_fit import FitError, fit_partner, to_toml
from replay.pipelines import make_pipeline
from replay.readers.writers import write_mcap
from replay.scenarios import get_scenario
from replay.studies.pick_and_place.fit import fit
from replay.studies.pick_and_place.handover import hand_over, partner_style
from replay.studies.pick_and_place.human import RULES, participant_style
from replay.studies.pick_and_place.scenario import FIDELITY, MAX_S, RATE_HZ, synthesize

#: recovery tolerances (6 participants x 10 trials; the docs give the errors measured)
TOL = {
    "reach_s": 0.05,  # s: the ±15 % per movement averaged over ~30 movements
    "grasp_s": 0.011,  # s: half a 20 ms tick (the person moves on at the first tick after it), + float
    "place_s": 0.011,
    "reaction_s": 0.011,  # s: a yield times the reaction to within a tick
    "watchfulness": 0.25,  # a proportion of ~10 seen conflicts
}


@pytest.fixture(scope="module")
def recovered() -> list[tuple[int, dict, dict]]:
    """(participant, fitted parameters, quality) for 6 participants x 10 synthesised trials."""
    out = []
    for p in range(1, 7):
        trials = [(f"p{p}-t{t}", synthesize(p, t, ik=False)) for t in range(1, 11)]
        params, quality = fit(trials)
        out.append((p, params, quality))
    return out


@pytest.mark.parametrize("name", sorted(TOL))
def test_the_fit_recovers_the_participants_timing_and_watching(recovered, name):
    for p, params, _ in recovered:
        true = getattr(participant_style(p, 0), name)
        e = params[name]
        if name == "reaction_s" and e.n == 0:
            assert math.isnan(e.value)  # no timed yield: left to the population
            continue
        assert abs(e.value - true) <= TOL[name], (p, name, e, true)
        assert e.n > 0 and e.se >= 0


def test_the_fit_recovers_the_choice_rule_and_a_change_of_mind_rate(recovered):
    for p, params, _ in recovered:
        style = participant_style(p, 0)
        assert RULES[int(params["rule"].value)] == style.rule, p
        # the changes of one's own mind: a count out of the ~10 reaches begun with a choice left,
        # consistent with the true probability (two-sided binomial test, p >= 0.01)
        e = params["p_change"]
        assert binomtest(round(e.value * e.n), e.n, style.p_change).pvalue >= 0.01, (p, e, style.p_change)


def test_the_fit_quality_has_the_residuals_and_the_held_out_trials(recovered):
    for _, _, quality in recovered:
        assert quality["residual_rms_m"] < 1e-6  # the synthetic hand is a minimum-jerk path exactly
        assert 0.0 < quality["heldout_duration_abs_err_s"] < 0.15  # the ±15 % a single movement varies
        assert 0.0 < quality["heldout_path_rms_m"] < 0.05
        assert quality["heldout_grasp_abs_err_s"] < 0.011


def test_a_log_without_what_the_fit_needs_names_it():
    log = synthesize(1, 1, ik=False)
    no_hand = log.replace(streams={k: v for k, v in log.streams.items() if k != "hand/pose"})
    with pytest.raises(FitError, match="no hand/pose stream"):
        fit([("no-hand.mcap", no_hand)])
    no_events = log.replace(events=[e for e in log.events if e.kind not in ("target", "change_of_mind")])
    with pytest.raises(FitError, match="no-target.mcap: no target event"):
        fit([("no-target.mcap", no_events)])
    with pytest.raises(FitError, match="no hand/pose stream"):
        hand_over(no_hand, int(log.start_ns) + 1_000_000_000, None, 0)


def test_the_scenario_registers_the_fit_the_hand_over_and_the_fidelity_streams():
    scen = get_scenario("pick-and-place")
    assert scen.fit_partner is not None and scen.hand_over is not None
    assert scen.fidelity == FIDELITY and scen.fidelity["hand/pose"] == 3


def test_a_fitted_style_fills_what_the_partner_file_lacks():
    log = synthesize(2, 1, ik=False)
    drawn = participant_style(2, 0)
    assert partner_style(log, None) is None  # the participant's own, drawn in the person's reset
    style = partner_style(log, {"reach_s": 0.9, "rule": 1.0, "reaction_s": float("nan")})
    assert style.reach_s == 0.9 and style.rule == RULES[1]
    assert style.reaction_s == drawn.reaction_s and style.grasp_s == drawn.grasp_s


# -- replay fidelity ----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def recorded(tmp_path_factory) -> list:
    """2 participants x 4 synthesised trials written as MCAP, and the partner file fitted to them."""
    folder = tmp_path_factory.mktemp("pp-logs")
    paths = []
    for p in (1, 2):
        for t in range(1, 5):
            path = folder / f"pick-and-place-p{p:02d}-t{t:03d}.mcap"
            write_mcap(synthesize(p, t, ik=False), path)
            paths.append(path)
    partner = folder / "partner.toml"
    partner.write_text(to_toml(fit_partner(paths)), encoding="utf-8")
    return [paths, partner]


def test_re_simulating_a_log_from_0_s_with_its_own_person_gives_it_back(recorded):
    paths, _ = recorded
    for path in paths[:3]:
        row = replay_fidelity(path, "dnf-anticipatory")
        assert row["hand_over_s"] == 0.0
        assert all(e["rms"] == 0.0 for e in row["errors"].values()), row["errors"]
        assert row["duration_s"]["recorded"] == row["duration_s"]["resimulated"]
        m = row["metrics"]["pp_collisions"]
        assert m["recorded"] == m["resimulated"]


def test_re_simulating_with_the_fitted_person_stays_within_the_stated_tolerance(recorded):
    paths, partner = recorded
    rows = [replay_fidelity(path, "dnf-anticipatory", partner=partner) for path in paths]
    hand = statistics.median(r["errors"]["hand/pose"]["rms"] for r in rows)
    dur = statistics.median(abs(r["duration_s"]["resimulated"] - r["duration_s"]["recorded"]) for r in rows)
    coll = statistics.mean(
        abs(r["metrics"]["pp_collisions"]["resimulated"] - r["metrics"]["pp_collisions"]["recorded"])
        for r in rows
    )
    assert 0.0 < hand < 0.1  # m, median over logs: the fitted timing shifts the later movements
    assert dur < 0.4  # s
    assert coll <= 0.5  # collisions per trial, mean |difference|


# -- a hand-over mid-trial ----------------------------------------------------------------------


def _run(log: Log, from_s: float, partner: dict | None = None):
    return run_hand_over(
        log,
        make_pipeline("dnf-anticipatory"),
        hand_over,
        from_s,
        rate_hz=RATE_HZ,
        seed=3,
        max_s=MAX_S,
        partner=partner,
    )


def test_a_hand_over_mid_reach_continues_the_recording():
    log = synthesize(3, 1)  # participant 3 reaches for C from 0.32 s to 1.18 s
    run = _run(log, 1.0)
    t_hand = int(log.start_ns) + 1_000_000_000
    for events in (run.outputs.events, run.world.events):
        marks = [e for e in events if e.kind == HAND_OVER_EVENT]
        assert [e.t_ns for e in marks] == [t_hand]
    world = run.world
    for name, rec in log.streams.items():
        s = world[name]
        steps = np.diff(s.t_ns)
        assert np.all(steps == steps[0]), name  # one stream, one tick grid across the hand-over
        i, j = int(np.searchsorted(s.t_ns, t_hand)), int(np.searchsorted(rec.t_ns, t_hand))
        # the state at the tick is the log's
        np.testing.assert_allclose(s.values[i], rec.values[j], atol=1e-9, err_msg=name)
    hand, rec = world["hand/pose"].values[:, :3], log["hand/pose"].values[:, :3]
    k = int(np.searchsorted(world["hand/pose"].t_ns, t_hand))
    # the reach under way goes on as recorded (its duration fitted to the path so far) ...
    np.testing.assert_allclose(hand[k : k + 8], rec[k : k + 8], atol=1e-6)
    # ... and the hand's path is as smooth as the recording's across the tick
    assert (
        np.linalg.norm(np.diff(hand[k - 5 : k + 5], axis=0), axis=1).max()
        <= np.linalg.norm(np.diff(rec, axis=0), axis=1).max()
    )
    assert world.metadata["hand_over_s"] == 1.0


@pytest.mark.parametrize("from_s", [1.7, 3.0])
def test_a_hand_over_is_deterministic_and_takes_up_every_phase(from_s):
    log = synthesize(1, 2, ik=False)
    a, b = _run(log, from_s), _run(log, from_s, partner={"reach_s": 0.9})
    again = _run(log, from_s)
    assert a.world == again.world and a.outputs == again.outputs
    assert a.world != b.world  # the fitted style is used
    t_hand = int(log.start_ns) + int(from_s * 1e9)
    phase = log["truth/human_phase"]
    i = int(np.searchsorted(phase.t_ns, t_hand))
    j = int(np.searchsorted(a.world["truth/human_phase"].t_ns, t_hand))
    assert a.world["truth/human_phase"].values[j, 0] == phase.values[i, 0]  # the person's phase carries over
    assert any(e.kind == "trial_end" for e in a.world.events)


def test_the_hand_over_world_log_joins_the_recording_and_the_re_simulation():
    log = synthesize(2, 2, ik=False)
    run = _run(log, 2.5)
    t_hand = int(log.start_ns) + 2_500_000_000
    assert [e for e in run.world.events if e.t_ns < t_hand] == [e for e in log.events if e.t_ns < t_hand]
    for name, rec in log.streams.items():
        s = run.world[name]
        before = s.t_ns < t_hand
        np.testing.assert_array_equal(s.values[before], rec.values[rec.t_ns < t_hand], err_msg=name)
        assert s.t_ns[-1] >= t_hand  # and the re-simulation after it
    for name in FIDELITY:
        assert math.isfinite(stream_error(log, run.world, name, 3, t_hand))
