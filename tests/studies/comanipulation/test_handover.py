"""The co-manipulation person fitted to recordings, and a recording continued in closed loop.

Parameter recovery on synthesised trials whose true parameters are known (``participant_params``),
replay fidelity (a log re-simulated from 0 s with the controller that drove it, with the scenario's
own person and with the fitted one), and a hand-over mid-trial. The tolerances are those
docs/studies/comanipulation.md states ("Fitted partner and hand-over")."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from replay.fidelity import replay_fidelity
from replay.handover import HAND_OVER_EVENT, run_hand_over
from replay.log import Log
from replay.partner_fit import FitError, fit_partner, to_toml
from replay.pipelines import make_pipeline
from replay.readers import open_log
from replay.readers.writers import write_mcap
from replay.scenarios import get_scenario
from replay.studies.comanipulation.fit import fit, params_from, recording, replay
from replay.studies.comanipulation.handover import hand_over
from replay.studies.comanipulation.human import ComanipHuman, participant_params
from replay.studies.comanipulation.scenario import CONTROL_DT_NS, CONTROL_HZ, MAX_S, synthesize

PASSIVE = "test:comanip-passive"  # the robot renders the box's admittance only: the person leads
PARTICIPANTS = (1, 2)
TRIALS = (1, 2)  # Ts-S1 and Ts-S2: four sub-tasks each, 35-43 s

#: recovery tolerances per participant (2 passive test trials each); absolute ...
TOL_ABS = {"delay_s": 0.015, "lift_n": 0.3, "muscle_tau_s": 0.015}
#: ... and relative to the true value
TOL_REL = {
    "speed_m_s": 0.05,
    "noise_n": 0.15,
    "noise_tau_s": 0.25,
    "wrist_noise_nm": 0.2,
    "movement_stiffness": 0.3,
    "stiffness": 0.35,
}
#: fidelity from 0 s (the re-simulation draws its own aims and noise, so it is not the recording)
FIDELITY = {"object/pose": 0.30, "human/wrench": 8.0}  # RMS, m and N
HUMAN_FORCE_N = 1.0  # |re-simulated − recorded| mean human force (N), the study's main metric
DURATION_S = 6.0  # |re-simulated − recorded| trial duration (s)
HAND_S = 10.0  # the mid-trial hand-over (s from the log's start)


def _true(participant: int) -> dict[str, float]:
    p = participant_params(participant, 0, "testing").to_json()
    p["movement_stiffness"] = p["stiffness"] * p["move_fraction"]
    return p


@pytest.fixture(scope="module")
def trials() -> dict[int, list[tuple[str, Log]]]:
    return {p: [(f"p{p}-t{t}", synthesize(p, t, 0, PASSIVE)) for t in TRIALS] for p in PARTICIPANTS}


@pytest.fixture(scope="module")
def recovered(trials) -> dict[int, tuple[dict, dict]]:
    return {p: fit(trials[p]) for p in PARTICIPANTS}


@pytest.fixture(scope="module")
def files(trials, tmp_path_factory) -> dict[str, object]:
    """Participant 1's trials as files, and its partner file (``replay fit-partner``'s)."""
    folder = tmp_path_factory.mktemp("comanip-handover")
    paths = []
    for name, log in trials[1]:
        path = folder / f"{name}.mcap"
        write_mcap(log, path)
        paths.append(path)
    partner = folder / "partner.toml"
    partner.write_text(to_toml(fit_partner(paths)))
    return {"logs": paths, "partner": partner}


@pytest.mark.parametrize("name", sorted({**TOL_ABS, **TOL_REL}))
def test_the_fit_recovers_the_participants_parameters(recovered, name):
    for p, (params, _) in recovered.items():
        true = _true(p)[name]
        e = params[name]
        assert e.n > 0 and (e.n == 1 or e.se >= 0), (p, name, e)
        err = abs(e.value - true)
        tol = TOL_ABS[name] if name in TOL_ABS else TOL_REL[name] * true
        assert err <= tol, (p, name, e.value, true)


def test_what_the_recording_cannot_tell_is_left_out(recovered):
    for params, quality in recovered.values():
        for name in ("force_max_n", "aim_error", "learn_rate"):
            assert name not in params
        assert quality["trials_fitted"] == len(TRIALS)
        # the residual is the tremor's innovations per sample and the sensor's noise (0.1 N)
        assert 0.1 < quality["residual_force_rms_n"] < 0.4
        # a held-out trial's force predicted with the others' parameters: the tremor and misfit
        assert quality["heldout_force_rms_n"] < 3.0


@pytest.mark.parametrize("partner", [False, True])
def test_a_log_re_simulated_from_0_s_with_its_controller_stays_near_the_recording(files, partner):
    path = files["logs"][1]
    row = replay_fidelity(path, "comanip-passive", files["partner"] if partner else None, 0.0)
    assert row["hand_over_s"] == 0.0
    for name, tol in FIDELITY.items():
        assert math.isfinite(row["errors"][name]["rms"]) and row["errors"][name]["rms"] <= tol, (name, row)
    force = row["metrics"]["human_force"]
    assert abs(force["resimulated"] - force["recorded"]) <= HUMAN_FORCE_N, force
    d = row["duration_s"]
    assert abs(d["resimulated"] - d["recorded"]) <= DURATION_S, d


def _run(path, partner: dict | None, seed: int = 0):
    log = open_log(path)
    return log, run_hand_over(
        log, make_pipeline("comanip-passive"), get_scenario("comanipulation").hand_over_setup(), HAND_S,
        rate_hz=CONTROL_HZ, seed=seed, max_s=MAX_S, partner=partner,
    )  # fmt: skip


def test_a_hand_over_mid_trial_is_marked_continuous_and_deterministic(files):
    from replay.partner_fit import partner_for

    path = files["logs"][0]
    log0 = open_log(path)
    partner = partner_for(files["partner"], dict(log0.metadata), "comanipulation")
    log, a = _run(path, partner)
    _, b = _run(path, partner)
    tick = log.start_ns + int(HAND_S * 1e9)
    for run in (a, b):
        assert [e.t_ns for e in run.outputs.events if e.kind == HAND_OVER_EVENT] == [tick]
        assert [e.t_ns for e in run.world.events if e.kind == HAND_OVER_EVENT] == [tick]
    for name in ("object/pose", "object/twist", "human/wrench", "task/target"):
        s = a.world[name]
        assert np.all(np.diff(s.t_ns) > 0), name
        i = int(np.searchsorted(s.t_ns, tick))
        assert s.t_ns[i] == tick and s.t_ns[i] - s.t_ns[i - 1] <= CONTROL_DT_NS, name
    pose, force = a.world["object/pose"], a.world["human/wrench"]
    i = int(np.searchsorted(pose.t_ns, tick))
    assert np.linalg.norm(pose.values[i, :2] - pose.values[i - 1, :2]) < 0.005  # m: no jump
    j = int(np.searchsorted(force.t_ns, tick))
    assert np.linalg.norm(force.values[j, :2] - force.values[j - 1, :2]) < 2.0  # N: sensor noise, tremor
    # the first second after the hand-over follows the recording's box
    rec = log["object/pose"]
    k = (rec.t_ns >= tick) & (rec.t_ns <= tick + 1_000_000_000)
    idx = np.searchsorted(pose.t_ns, rec.t_ns[k])
    assert np.sqrt(np.mean(np.sum((pose.values[idx, :2] - rec.values[k, :2]) ** 2, axis=1))) < 0.02
    # the same inputs, the same run
    for name in a.world.streams:
        assert np.array_equal(a.world[name].values, b.world[name].values, equal_nan=True), name
    for name in a.outputs.streams:
        assert np.array_equal(a.outputs[name].values, b.outputs[name].values, equal_nan=True), name
    assert a.world.events == b.world.events


def test_the_hand_over_rebuilds_the_world_and_the_persons_plan(files):
    log = open_log(files["logs"][0])
    tick = log.start_ns + int(HAND_S * 1e9)
    hand = hand_over(log, tick, None, 0)
    s = hand.state
    i = int(np.searchsorted(log["object/pose"].t_ns, tick, side="right")) - 1
    assert s.t_ns == tick and (s.x, s.y) == tuple(log["object/pose"].values[i, :2])
    assert (s.vx, s.vy) == tuple(log["object/twist"].values[i, :2])
    ends = sum(e.kind == "subtask_end" and e.t_ns <= tick for e in log.events)
    assert s.subtask == ends and not s.finished
    shown = int(log["task/target"].values[i, 3])
    assert hand.world.shown_target(s) == shown
    # the person has adopted what the display showed a delay before, and keeps it through reset
    human = hand.human
    assert isinstance(human, ComanipHuman) and human.resume is not None
    assert human.resume["target"] == shown
    from replay.pipelines.base import Context

    human.reset(Context(hand.task, dict(log.metadata), np.random.default_rng(0), CONTROL_DT_NS))
    assert human.target == shown and human.t_last == human.resume["t_last"]
    assert human.params == participant_params(1, 0, "testing")  # no partner file: the log's person


def test_a_person_resumed_from_a_snapshot_acts_as_the_replayed_one(trials):
    # without noise a resumed person continues exactly as the one it was taken from
    name, log = trials[1][0]
    rec = recording(name, log)
    quiet = dataclasses.replace(participant_params(1, 0, "testing"), noise_n=0.0, wrist_noise_nm=0.0)
    tick = int(rec.t_ns[1250])
    replayed, _ = replay(quiet, rec, until_ns=tick)
    from replay.pipelines.base import Context

    resumed = ComanipHuman(quiet, rec.locations, rec.compensation, resume=replayed.snapshot())
    resumed.reset(Context({}, {}, np.random.default_rng(5), CONTROL_DT_NS))
    for i in range(1250, 1400):  # 1.2 s, no adoption in it
        args = (int(rec.t_ns[i]), rec.x[i], rec.y[i], rec.vx[i], rec.vy[i], int(rec.shown[i]))
        assert resumed.respond(*args) == replayed.respond(*args), i


def test_fitted_values_override_the_drawn_person_and_the_rest_is_kept():
    base = participant_params(3, 0, "testing")
    p = params_from({"delay_s": 0.2, "stiffness": float("nan"), "movement_stiffness": 100.0}, base)
    assert p.delay_s == 0.2 and p.stiffness == base.stiffness
    assert p.move_fraction == pytest.approx(100.0 / base.stiffness)
    assert p.force_max_n == base.force_max_n and p.aim_error == base.aim_error


@pytest.mark.parametrize("missing", ["human/wrench", "object/twist", "task/target"])
def test_a_log_without_a_needed_stream_is_refused_naming_it(trials, missing):
    name, log = trials[1][0]
    cut = Log.from_streams(
        [s for n, s in log.streams.items() if n != missing], log.events, log.segments, log.metadata
    )
    with pytest.raises(FitError, match=f"no {missing} stream"):
        fit([("cut.mcap", cut)])
    with pytest.raises(FitError, match=f"no {missing} stream"):
        hand_over(cut, int(log.start_ns) + CONTROL_DT_NS * 100, None, 0)
