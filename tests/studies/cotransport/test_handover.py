"""The co-transport person fitted to recordings, a recording re-simulated with it (replay fidelity),
and a recording continued in closed loop from a tick (the hand-over).

Stated tolerances (docs/studies/cotransport.md, "Fitted partner and hand-over"), on synthesised
demonstrations whose true person is ``participant_params(p, SEED)``: feed-forward 5 %, speed 7 %,
stiffness 20 %, damping 15 % or 4 N·s/m, the force limit 13 % where a trial pushes at it, the
re-planning interval half a 20 ms tick, the reaction delay 25 %, the dwell half a tick, the lift
0.1 N, the tremor 10 % and its time constant 40 %; the share of decoy reaches is the recorded
share exactly (the plans' draws, within binomial error of the true probability)"""

from __future__ import annotations

import dataclasses
import math
import tomllib

import numpy as np
import pytest
from typer.testing import CliRunner

from replay.cli import app
from replay.fidelity import replay_fidelity
from replay.handover import HAND_OVER_EVENT, run_hand_over
from replay.log import Log
from replay.metrics.cotransport import collab_ratio
from replay.partner_fit import FitError, partner_for
from replay.pipelines import make_pipeline
from replay.readers import open_log
from replay.readers.writers import write_mcap
from replay.studies.cotransport import scenario as ct
from replay.studies.cotransport.fit import fit
from replay.studies.cotransport.handover import hand_over, replayed_events
from replay.studies.cotransport.human import participant_params

runner = CliRunner()
SEED = 0
DEMONSTRATOR = "replay.studies.cotransport.handover:demonstrator"  # each log's own teleoperator
PEOPLE, TRIALS = (1, 2, 3, 4), (1, 2, 3)

#: name -> (relative tolerance, absolute tolerance): |fitted - true| <= max(rel * |true|, abs)
TOLERANCE = {
    "feedforward": (0.05, 0.0),
    "speed_m_s": (0.07, 0.0),
    "stiffness": (0.20, 0.0),
    "damping": (0.15, 4.0),
    "force_max_n": (0.13, 0.0),
    "replan_s": (0.0, 0.0101),  # identified to the 20 ms tick: the bin's middle
    "delay_s": (0.25, 0.0),
    "dwell_s": (0.0, 0.0101),
    "lift_n": (0.0, 0.1),
    "tremor_n": (0.10, 0.0),
    "tremor_tau_s": (0.40, 0.0),
}


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    """Four participants (the four force styles) x three demonstrations, written as MCAP."""
    folder = tmp_path_factory.mktemp("ct")
    for p in PEOPLE:
        for t in TRIALS:
            write_mcap(ct.synthesize(p, t, SEED, "demo"), folder / f"cotransport-p{p:02d}-t{t:03d}.mcap")
    return folder


@pytest.fixture(scope="module")
def partner_file(logs, tmp_path_factory):
    out = tmp_path_factory.mktemp("p") / "partner.toml"
    res = runner.invoke(app, ["fit-partner", str(logs), "--out", str(out)])
    assert res.exit_code == 0, res.output
    return out


@pytest.fixture(scope="module")
def fitted(partner_file) -> dict:
    return tomllib.loads(partner_file.read_text())


def _path(logs, p: int, t: int):
    return logs / f"cotransport-p{p:02d}-t{t:03d}.mcap"


def test_the_fit_recovers_each_participants_true_person_within_the_stated_errors(fitted):
    assert fitted["scenario"] == "cotransport"
    for p in PEOPLE:
        true = participant_params(p, SEED)
        got = fitted["participant"][str(p)]
        assert got["trials"] == len(TRIALS)
        for name, (rel, tol) in TOLERANCE.items():
            if name == "force_max_n" and name not in got:
                continue  # no trial pushed at the limit: left to the population
            value = got[name]["value"]
            want = getattr(true, name)
            assert abs(value - want) <= max(rel * abs(want), tol), (p, name, value, want)
        plans = [ct.synthesize(p, t, SEED, "plan").metadata["plan"]["reaches"] for t in TRIALS]
        decoys = [r["decoy"] >= 0 for plan in plans for r in plan]
        assert got["p_change"]["n"] == len(decoys)  # reaches, not trials
        assert got["p_change"]["value"] == pytest.approx(sum(decoys) / len(decoys), abs=1e-12)
        p_true, n = true.p_change, len(decoys)
        assert abs(got["p_change"]["value"] - p_true) <= 3 * math.sqrt(p_true * (1 - p_true) / n)
        for name in ("wrist_k", "wrist_d", "wrist_tremor_nm"):  # not identified: the population's
            assert name not in got
    # the force limit shows where the person pushes at it: the gentle and firm styles do here
    assert "force_max_n" in fitted["participant"]["1"] and "force_max_n" in fitted["participant"]["2"]


def test_the_fits_residual_is_the_tremor_and_the_heldout_trials_are_predicted(fitted):
    for p in PEOPLE:
        true = participant_params(p, SEED)
        q = fitted["participant"][str(p)]["quality"]
        floor = math.sqrt(2.0) * math.hypot(true.tremor_n, 0.15)  # planar tremor and sensor noise
        assert floor * 0.9 < q["residual_rms_n"] < 1.2 * floor, (p, q)
        assert q["heldout_force_rms_n"] < 1.3 * q["residual_rms_n"] + 0.2, (p, q)
        assert q["heldout_dwell_abs_err_s"] < 0.011


def test_a_log_without_what_the_fit_needs_names_it(logs):
    log = open_log(_path(logs, 1, 1))
    no_force = dataclasses.replace(log, streams={k: v for k, v in log.streams.items() if k != "human/wrench"})
    with pytest.raises(FitError, match="no human/wrench stream"):
        fit([("x.mcap", no_force)])
    no_pose = dataclasses.replace(log, streams={k: v for k, v in log.streams.items() if k != "robot/ee_pose"})
    with pytest.raises(FitError, match="no robot/ee_pose stream"):
        fit([("x.mcap", no_pose)])
    no_targets = Log.from_streams(list(log.streams.values()), [e for e in log.events if e.kind != "target"],
                                  metadata=dict(log.metadata))  # fmt: skip
    with pytest.raises(FitError, match="x.mcap: no target event"):
        fit([("x.mcap", no_targets)])
    with pytest.raises(FitError, match="no human/wrench stream"):  # the hand-over needs it too
        hand_over(no_force, int(log.start_ns) + 2_000_000_000, None, 0)


def _fidelity(logs, p: int, t: int, partner=None, seed: int | None = None) -> dict:
    s = ct.run_seed(p, t, SEED) if seed is None else seed
    return replay_fidelity(_path(logs, p, t), DEMONSTRATOR, partner=partner, seed=s)


@pytest.mark.parametrize(("p", "t"), [(1, 2), (3, 1)])
def test_resimulated_from_the_start_with_its_own_person_and_noise_the_recording_is_reproduced(logs, p, t):
    """From 0 s, the demonstrator and the run's seed: only the sensor offset is estimated."""
    row = _fidelity(logs, p, t)
    assert row["hand_over_s"] == 0.0
    assert row["errors"]["robot/ee_pose"]["rms"] < 1e-3  # m
    # the re-simulation is sampled at the 50 Hz ticks, the recording at 1 kHz: held 20 ms
    assert row["errors"]["human/wrench"]["rms"] < 1.5  # N
    assert row["duration_s"]["recorded"] == pytest.approx(row["duration_s"]["resimulated"], abs=0.021)
    hf = row["metrics"]["human_force"]
    assert hf["resimulated"] == pytest.approx(hf["recorded"], abs=0.15)  # 50 Hz against 1 kHz samples


@pytest.mark.parametrize(("p", "t"), [(2, 1), (4, 2)])
def test_resimulated_with_the_fitted_person_and_other_noise_the_recording_is_followed(
    logs, partner_file, p, t
):
    """With the fitted person and another noise draw: within the stated tolerance."""
    for partner, seed in ((None, 0), (partner_file, 0), (partner_file, None)):
        row = _fidelity(logs, p, t, partner, seed)
        assert row["errors"]["robot/ee_pose"]["rms"] < 0.06, (partner, seed, row["errors"])
        assert row["errors"]["human/wrench"]["rms"] < 8.0, (partner, seed, row["errors"])
        assert abs(row["duration_s"]["recorded"] - row["duration_s"]["resimulated"]) < 0.5
        hf = row["metrics"]["human_force"]
        assert abs(hf["resimulated"] - hf["recorded"]) < 0.6, (partner, seed, hf)


def _run(log: Log, partner, from_s: float, seed: int = 5, pipeline: str = "ct-admittance"):
    setup = ct.SCENARIO.hand_over_setup()
    return run_hand_over(log, make_pipeline(pipeline), setup, from_s, rate_hz=ct.CONTROL_HZ,
                         seed=seed, max_s=ct.MAX_S, partner=partner)  # fmt: skip


def test_a_hand_over_mid_trial_continues_the_recording(logs, partner_file):
    path = _path(logs, 2, 2)
    log = open_log(path)
    partner = partner_for(partner_file, dict(log.metadata), "cotransport")
    run = _run(log, partner, 3.0)
    t_hand = int(log.start_ns) + 3_000_000_000
    w = run.world
    marks = [e for e in w.events if e.kind == HAND_OVER_EVENT]
    assert [e.t_ns for e in marks] == [t_hand] and run.outputs.metadata["hand_over_s"] == 3.0
    assert [e.t_ns for e in run.outputs.events if e.kind == HAND_OVER_EVENT] == [t_hand]
    # the recording before the tick, re-simulated from it: one stream each, no step at the tick
    pose = w["robot/ee_pose"]
    assert np.all(np.diff(pose.t_ns) > 0)
    i = int(np.searchsorted(pose.t_ns, t_hand))
    rec = log["robot/ee_pose"]
    j = int(np.searchsorted(rec.t_ns, t_hand))
    held = rec.values[np.searchsorted(rec.t_ns, pose.t_ns[: i + 1], side="right") - 1]
    assert np.array_equal(pose.values[: i + 1], held)  # the recording at the ticks, then the tick's own row
    step = np.linalg.norm(np.diff(pose.values[i - 3 : i + 4, :2], axis=0), axis=1)
    assert (
        step.max() < 3 * np.linalg.norm(np.diff(rec.values[j - 3 : j + 4, :2], axis=0), axis=1).max() + 1e-3
    )
    force = w["human/wrench"]
    k = int(np.searchsorted(force.t_ns, t_hand))
    assert np.array_equal(
        force.values[k], log["human/wrench"].values[int(np.searchsorted(log["human/wrench"].t_ns, t_hand))]
    )
    assert np.abs(force.values[k + 1, :2] - force.values[k, :2]).max() < 5.0  # N over the first tick
    # the person decides as the recorded one did up to the tick, then runs on to the trial's end
    recorded = [(e.t_ns, e.kind) for e in log.events if e.kind in ("target", "change_of_mind", "reached")]
    assert [(e.t_ns, e.kind) for e in replayed_events(log, t_hand, partner)] == [
        r for r in recorded if r[0] < t_hand
    ]
    after = [e for e in w.events if e.t_ns >= t_hand]
    assert [e.kind for e in after if e.kind == "trial_end"] == ["trial_end"]
    assert {e.kind for e in after} >= {"reached"}
    # deterministic: the same hand-over twice gives the same outputs and world
    again = _run(log, partner, 3.0)
    for name, s in run.outputs.streams.items():
        assert np.array_equal(s.values, again.outputs[name].values, equal_nan=True)
    for name, s in w.streams.items():
        assert np.array_equal(s.t_ns, again.world[name].t_ns) and np.array_equal(
            s.values, again.world[name].values
        )


def test_the_hand_over_cli_writes_the_run(logs, partner_file, tmp_path):
    path = _path(logs, 3, 2)
    out = tmp_path / "run"
    res = runner.invoke(app, ["run", str(path), "-p", "ct-hold", "--closed-loop", "--from", "2.0",
                              "--partner", str(partner_file), "--out", str(out)])  # fmt: skip
    assert res.exit_code == 0, res.output
    assert "handed over at 2.000 s" in res.output
    world = open_log(out / "world.parquet")
    assert world.metadata["hand_over_s"] == 2.0
    assert math.isfinite(collab_ratio(world))
