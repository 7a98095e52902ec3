"""The assembly person fitted to recordings, the recording re-simulated with it (replay fidelity),
and a recording continued in closed loop from a tick (the hand-over).

Stated tolerances (docs/studies/assembly.md, "Fitted partner and hand-over"), on synthesised logs
whose true person is ``participant(p, SEED)``: reach duration 0.02 s, curvature 0.008 m, tracking
noise 3 %, each piece's slowness 0.01 (half a 0.1 s tick over a 5-8 s task), the preferred order
exact, the reaction delay 0.025 s (half the tick interval a photo-released wait bounds it to)."""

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
from replay.partner_fit import FitError
from replay.pipelines import make_pipeline
from replay.readers import open_log
from replay.readers.writers import write_mcap
from replay.scenarios import get_scenario, synthesize_logs
from replay.studies.assembly.fit import fit
from replay.studies.assembly.handover import hand_over
from replay.studies.assembly.scenario import participant, synthesize

runner = CliRunner()
SEED = 0
FIXED = "assembly-fixed-sequence"


def _write(logs, folder):
    for log in logs:
        write_mcap(log, folder / f"{log.metadata['log_id']}.mcap")
    return folder


@pytest.fixture(scope="module")
def hindsight(tmp_path_factory):
    """Two participants × three trials run by the hindsight robot (the study's algorithm)."""
    return _write(
        synthesize_logs("assembly", participants=2, trials=3, seed=SEED), tmp_path_factory.mktemp("h")
    )


@pytest.fixture(scope="module")
def fixed(tmp_path_factory):
    """Four participants × two trials run by the fixed sequence: it photographs WP3 while the person
    waits for it, so the waits the reaction delay is fitted from occur."""
    logs = synthesize_logs("assembly", participants=4, trials=2, seed=SEED, condition=FIXED)
    return _write(logs, tmp_path_factory.mktemp("f"))


def _fit_file(folder, out) -> dict:
    res = runner.invoke(app, ["fit-partner", str(folder), "--out", str(out)])
    assert res.exit_code == 0, res.output
    return tomllib.loads(out.read_text())


@pytest.fixture(scope="module")
def partner_file(hindsight, tmp_path_factory):
    return tmp_path_factory.mktemp("p") / "partner.toml"


@pytest.fixture(scope="module")
def fitted(hindsight, partner_file) -> dict:
    return _fit_file(hindsight, partner_file)


def test_the_fit_recovers_each_participants_true_person_within_the_stated_errors(fitted):
    assert fitted["scenario"] == "assembly"
    for p in (1, 2):
        true = participant(p, SEED)
        got = fitted["participant"][str(p)]
        assert got["trials"] == 3
        assert abs(got["reach_s"]["value"] - true.reach_s) < 0.02  # s
        assert abs(got["curvature"]["value"] - true.curvature) < 0.008  # m
        assert abs(got["noise_m"]["value"] / true.noise_m - 1) < 0.03
        for g, s in zip(true.order, true.slowness, strict=True):
            assert abs(got[f"slowness_{g}"]["value"] - s) < 0.01
        order = sorted(true.order, key=lambda g: got[f"rank_{g}"]["value"])
        assert tuple(order) == true.order
        q = got["quality"]
        # the held-out path is predicted to the tracking noise (a 3-D distance: √3 σ per sample)
        assert q["heldout_path_rms_m"] < 2.0 * true.noise_m
        assert q["heldout_work_abs_err_s"] < 0.05  # s: within half a tick
        assert q["heldout_order_agreement"] > 0.7
        assert abs(q["residual_rms_m"] / true.noise_m - 1) < 0.03


def test_the_reaction_delay_and_the_sounds_use_come_from_waits_a_photo_released(fixed, tmp_path):
    got = _fit_file(fixed, tmp_path / "fixed.toml")["participant"]
    with_wait = [p for p in got if "reaction_s" in got[p]]
    assert len(with_wait) >= 3  # the fixed sequence makes the person wait for WP3's photo
    for p in with_wait:
        true = participant(int(p), SEED)
        assert abs(got[p]["reaction_s"]["value"] - true.reaction_s) <= 0.025 + 1e-9  # s
        ranks = {g: got[p][f"rank_{g}"] for g in true.order}
        if got[p]["quality"]["orders_consistent"] == 1:
            assert tuple(sorted(true.order, key=lambda g: ranks[g]["value"])) == true.order
        else:  # WP3, photographed last by the fixed sequence, is never chosen against: flagged
            assert ranks["WP3"]["se"] > 0
        w = got[p]["watchfulness"]
        # a proportion of few waits: within two binomial errors at the true value, plus one wait
        n = w["n"]
        assert (
            abs(w["value"] - true.watchfulness)
            <= 2 * math.sqrt(true.watchfulness * (1 - true.watchfulness) / n) + 1 / n
        )


def test_a_trial_re_simulated_from_the_start_with_its_seed_is_the_recording(hindsight):
    path = sorted(hindsight.glob("*.mcap"))[1]
    meta = open_log(path).metadata
    seed = int(meta["seed"]) * 1000 + int(meta["trial"])  # the synthesis' run seed
    row = replay_fidelity(path, str(meta["pipeline"]), seed=seed)
    assert {k: e["rms"] for k, e in row["errors"].items()} == {"hand/pose": 0.0, "robot/ee_pose": 0.0}
    assert row["duration_s"]["recorded"] == row["duration_s"]["resimulated"]
    for m in row["metrics"].values():
        assert m["recorded"] == m["resimulated"]


@pytest.mark.parametrize("with_partner", [False, True])
def test_re_simulation_reproduces_the_recording_within_the_stated_tolerance(
    hindsight, partner_file, fitted, with_partner
):
    """Another seed (other tracking noise, other draws of watching and of the sound). Where the
    person makes the recorded choices, the hand's error is the two tracking noises (√6 σ ≈ 2.45 σ)
    and the camera's a few mm; where a watching draw changes a choice, the trial takes another
    course (up to 8 σ and 0.15 m). The completion time is within 1 s in every trial."""
    hand, camera = [], []
    for path in sorted(hindsight.glob("*.mcap")):
        meta = open_log(path).metadata
        noise = participant(int(meta["participant"]), SEED).noise_m
        row = replay_fidelity(path, str(meta["pipeline"]), partner=partner_file if with_partner else None)
        hand.append(row["errors"]["hand/pose"]["rms"] / noise)
        camera.append(row["errors"]["robot/ee_pose"]["rms"])
        done = row["metrics"]["task_completion_time"]
        assert abs(done["resimulated"] - done["recorded"]) <= 1.0 + 1e-9  # s
        assert row["metrics"]["constraint_violations"]["resimulated"] == 0
    assert sum(h < 2.6 for h in hand) >= len(hand) / 2 and max(hand) < 8.0
    assert sum(c < 0.01 for c in camera) >= len(camera) / 2 and max(camera) < 0.15  # m


def _noise_free(p: int = 2) -> Log:
    return synthesize(p, 1, SEED, condition=FIXED, partner={"tracking_noise": 1e-6})


def _hand(log: Log, from_s: float, partner=None, seed: int = 0):
    scen = get_scenario("assembly")
    pipe = make_pipeline(str(log.metadata["pipeline"]))
    return run_hand_over(log, pipe, scen.hand_over_setup(), from_s, scen.rate_hz, seed, scen.max_s, partner)


def _after(log: Log, run, name: str, tick: int, seconds: float) -> float:
    """The largest difference (first three columns) between the recording's stream and the run's
    over ``seconds`` from ``tick``."""
    rec, sim = log[name], run.world[name]
    window = rec.t_ns[(rec.t_ns >= tick) & (rec.t_ns <= tick + int(seconds * 1e9))]
    a = rec.values[np.searchsorted(rec.t_ns, window), :3]
    b = sim.values[np.searchsorted(sim.t_ns, window), :3]
    assert np.array_equal(sim.t_ns[np.searchsorted(sim.t_ns, window)], window)
    return float(np.abs(a - b).max())


def test_a_hand_over_mid_trial_marks_the_tick_and_continues_the_recorded_station():
    log = _noise_free()
    run = _hand(log, 12.34)
    tick = log.start_ns + 12_400_000_000  # the first 10 Hz tick at or after 12.34 s
    for out in (run.world, run.outputs):
        marks = [e for e in out.events if e.kind == HAND_OVER_EVENT]
        assert [e.t_ns for e in marks] == [tick]
    assert run.world.metadata["hand_over_s"] == pytest.approx(12.4)
    for name in ("hand/pose", "robot/ee_pose", "human/phase", "task/robot_done"):
        s = run.world[name]
        assert np.all(np.diff(s.t_ns) == 100_000_000), name  # one stream, one tick apart, across the tick
    rec, sim = log["robot/ee_pose"], run.world["robot/ee_pose"]
    at = int(np.searchsorted(rec.t_ns, tick))
    # the camera goes on from the recorded one (the recorded commands drive the joints to it)
    assert np.abs(sim.values[at, :3] - rec.values[at, :3]).max() < 1e-9
    # noise-free, the person continues exactly: the next 2 s of the hand are the recording's
    assert _after(log, run, "hand/pose", tick, 2.0) < 1e-5
    assert _after(log, run, "human/phase", tick, 2.0) == 0


@pytest.mark.parametrize("from_s", [0.8, 6.05, 31.0])
def test_a_hand_over_mid_reach_or_work_carries_on_the_recorded_hand(from_s):
    """At the start of the first reach, during work, and while waiting for WP3's photo."""
    log = _noise_free()
    run = _hand(log, from_s)
    tick = log.start_ns + int(round(math.ceil(from_s * 10 - 1e-9) * 1e8))
    assert _after(log, run, "hand/pose", tick, 1.0) < 1e-5


def test_a_hand_over_is_deterministic(fitted, partner_file, hindsight):
    from replay.partner_fit import partner_for

    log = open_log(sorted(hindsight.glob("*.mcap"))[0])
    partner = partner_for(partner_file, dict(log.metadata), "assembly")
    a, b = _hand(log, 9.0, partner, seed=3), _hand(log, 9.0, partner, seed=3)
    for x, y in ((a.world, b.world), (a.outputs, b.outputs)):
        assert x.streams.keys() == y.streams.keys()
        for name in x.streams:
            assert np.array_equal(x[name].t_ns, y[name].t_ns) and np.array_equal(
                x[name].values, y[name].values, equal_nan=True
            )
        assert x.events == y.events


def test_a_hand_over_through_the_cli(hindsight, partner_file, fitted, tmp_path):
    log = sorted(hindsight.glob("*.mcap"))[0]
    args = ["run", str(log), "-p", "assembly-hindsight", "--closed-loop", "--from", "2.0"]
    res = runner.invoke(app, [*args, "--partner", str(partner_file), "--out", str(tmp_path / "run")])
    assert res.exit_code == 0, res.output


def test_without_recorded_commands_the_joints_are_solved_for_the_recorded_camera():
    log = synthesize(2, 1, SEED)
    bare = _without(log, "robot/cmd_twist")
    rec = log["robot/ee_pose"]
    for s in (3.0, 7.5, 20.0):
        tick = log.start_ns + int(s * 1e9)
        state = hand_over(bare, tick, None, 0).state
        i = int(np.searchsorted(rec.t_ns, tick))
        assert np.linalg.norm(state.ee[:3] - rec.values[i, :3]) < 1e-5  # m
        assert abs(float(np.dot(state.ee[3:], rec.values[i, 3:]))) > 1 - 1e-9  # the same orientation


def _without(log: Log, name: str) -> Log:
    return dataclasses.replace(log, streams={k: v for k, v in log.streams.items() if k != name})


def test_a_log_lacking_what_the_fit_or_the_hand_over_needs_names_it():
    log = synthesize(1, 1, SEED)
    for missing in ("human/phase", "hand/pose"):
        bare = _without(log, missing)
        with pytest.raises(FitError, match=f"^x.mcap: no {missing} stream"):
            fit([("x.mcap", bare)])
        with pytest.raises(FitError, match=f"no {missing} stream"):
            hand_over(bare, log.start_ns + 2_000_000_000, None, 0)
    no_work = dataclasses.replace(log, events=[e for e in log.events if e.kind != "work_start"])
    with pytest.raises(FitError, match="no work_start event"):
        fit([("x.mcap", no_work)])
