"""Dynamic neural fields (issue #6): kernels, peaks, edges, batch == single trial, anticipation."""

from __future__ import annotations

import numpy as np
import pytest

from replay.motion import min_jerk
from replay.pipelines import dnf, make_pipeline
from replay.pipelines.base import Context, Observation

SLOTS = np.array(dnf.OBJECT_SLOTS_CM)
X = dnf.sample_positions()


def settle(coupling: dnf.Coupling, stimulus: np.ndarray, steps: int = 300) -> np.ndarray:
    """One field (the AOL slot) with one lateral kernel, no noise, driven to rest."""
    arch = dnf.Architecture(dnf.DnfParams("test", q=0.0, couplings=(coupling,)))
    state, stim = arch.reset(), np.zeros((1, 4, dnf.N_SAMPLES))
    stim[0, 0] = stimulus
    for _ in range(steps):
        state = arch.step(state, stim)
    return state.u[0, 0]


def peaks(u: np.ndarray) -> list[tuple[float, float]]:
    """Supra-threshold intervals (cm)."""
    above = np.concatenate([[False], u > 0, [False]])
    edges = np.flatnonzero(np.diff(above.astype(int)))
    return [(X[a], X[b - 1]) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def test_gaussian_with_global_inhibition_forms_one_peak_at_the_stronger_stimulus():
    stim = dnf.gauss_stimulus(np.array([12.5, 37.5]), 3.0, np.array([6.0, 7.0])).sum(axis=0)
    u = settle(dnf.Coupling("aol", "aol", "gauss", 2.8, 2.5, a_glob=-1.1), stim)
    found = peaks(u)
    assert len(found) == 1
    lo, hi = found[0]
    assert lo <= 37.5 <= hi
    assert u[25] < 0  # the weaker stimulus is suppressed
    # a local kernel without global inhibition lets both stimuli make a peak
    assert len(peaks(settle(dnf.Coupling("aol", "aol", "gauss", 1.5, 1.0), stim))) == 2


def test_mexican_hat_holds_several_peaks():
    stim = dnf.gauss_stimulus(SLOTS, 3.0, np.full(3, 5.0)).sum(axis=0)
    u = settle(dnf.Coupling("aol", "aol", "mexican-hat", 2.0, 1.0, 1.5, 0.5), stim)
    found = peaks(u)
    assert len(found) == 3
    for (lo, hi), slot in zip(found, SLOTS, strict=True):
        assert lo <= slot <= hi


def test_mexican_hat_peaks_outlast_their_stimuli_only_with_enough_excitation():
    """A peak is held by its own excitation: a strong hat keeps it after the stimulus goes."""
    c = dnf.Coupling("aol", "aol", "mexican-hat", 8.0, 3.0, 3.0, 6.0)
    arch = dnf.Architecture(dnf.DnfParams("test", q=0.0, couplings=(c,)))
    state, stim = arch.reset(), np.zeros((1, 4, dnf.N_SAMPLES))
    stim[0, 0] = dnf.gauss_stimulus(np.array([10.0, 40.0]), 3.0, np.array([6.0, 6.0])).sum(axis=0)
    for _ in range(200):
        state = arch.step(state, stim)
    for _ in range(200):
        state = arch.step(state, np.zeros_like(stim))
    assert len(peaks(state.u[0, 0])) == 2


def test_no_wrap_around_at_the_edges():
    stim = dnf.gauss_stimulus(np.array([1.0]), 3.0, np.array([8.0]))[0]
    u = settle(dnf.Coupling("aol", "aol", "gauss", 1.5, 1.0), stim)
    assert u[:4].max() > 0
    # a circular convolution would lift the far edge by the kernel's tail; here it stays at rest
    assert u[-10:].max() == pytest.approx(-5.0, abs=1e-9)
    m = dnf.coupling_matrix(dnf.Coupling("aol", "aol", "gauss", 1.0, 2.0))
    assert m[0, -1] == 0.0 and m[-1, 0] == 0.0
    assert m[0, 10] > 0 and m[0, 11] == 0.0  # truncated beyond 5 sigma = 10 samples


def _drive(arch: dnf.Architecture, steps: int, hands: np.ndarray, field_major: bool = False) -> np.ndarray:
    """Fields over ``steps`` with hand positions (B, steps, 3) and all objects present; stimuli
    C-ordered or stored field-major."""
    state = arch.reset()
    out = []
    present = np.ones((arch.trials, 3), dtype=bool)
    for k in range(steps):
        stim = dnf.field_major(arch.trials) if field_major else np.zeros((arch.trials, 4, dnf.N_SAMPLES))
        stim[:, 0] = dnf.hand_stimulus(hands[:, k], 0.0, 0.05)
        stim[:, 1] = dnf.object_stimulus(present, SLOTS, arch.params)
        state = arch.step(state, stim)
        out.append(state.u.copy())
    return np.stack(out, axis=1)


@pytest.mark.parametrize("noise_table", [True, False])
@pytest.mark.parametrize("preset", sorted(dnf.PRESETS))
def test_batch_equals_single_trial_bitwise(preset, noise_table):
    # 12 trials: the batch computes outputs only where a trial is awake, a single trial over the
    # whole field (dnf.SPARSE_OUTPUT_MIN_TRIALS), and the batch's stimuli are field-major where the
    # single trials' are C-ordered: the same bits all the same
    assert dnf.SPARSE_OUTPUT_MIN_TRIALS <= 12
    rng = np.random.default_rng(1)
    b, steps = 12, 120
    hands = np.cumsum(rng.normal(0, 0.01, (b, steps, 3)), axis=1) + np.array([-0.3, 0.0, 0.1])
    seeds = tuple(range(10, 10 + b))
    arch = dnf.Architecture(dnf.PRESETS[preset], seeds, noise_table=noise_table)
    batch = _drive(arch, steps, hands, field_major=True)
    for i, s in enumerate(seeds):
        arch = dnf.Architecture(dnf.PRESETS[preset], (s,), noise_table=noise_table)
        alone = _drive(arch, steps, hands[i : i + 1])
        assert np.array_equal(alone[0], batch[i])  # bitwise
    assert not np.array_equal(batch[0], batch[1])  # the trials do differ


def _reach_toward(slot: int, steps: int = 150, dt: float = 0.02) -> np.ndarray:
    rest, goal = np.array([-0.35, -0.05, 0.10]), np.array([0.0, SLOTS[slot] / 100 - 0.25, 0.05])
    t = np.arange(steps) * dt
    s = min_jerk((t - 1.0) / 1.0)[:, None]
    return (rest + s * (goal - rest))[None]


@pytest.mark.parametrize("preset", sorted(dnf.PRESETS))
def test_anticipatory_ael_avoids_the_humans_object_earlier(preset):
    # without a hand the AEL settles on an object; the hand then heads for that very object
    # (the hand rests where the reach will start, so the first 50 steps are the same)
    rest = np.tile([[[-0.35, -0.05, 0.10]]], (1, 50, 1))
    idle = _drive(dnf.Architecture(dnf.PRESETS[preset], (3,)), 50, rest)
    first = int(dnf.target_object(idle[0, -1, 3], SLOTS, 0.1))
    assert first >= 0
    hands = _reach_toward(first)

    def left_at(anticipatory: bool) -> float:
        u = _drive(dnf.Architecture(dnf.PRESETS[preset], (3,), anticipatory), hands.shape[1], hands)
        tgt = dnf.target_object(u[0, :, 3], SLOTS, 0.1)
        chosen = np.flatnonzero(tgt == first)
        assert chosen.size and chosen[0] < 50, "the AEL should first choose the object"
        # the tick from which the AEL never returns to the object
        return float(chosen[-1] + 1) if chosen[-1] + 1 < len(tgt) else np.inf

    ant, non = left_at(True), left_at(False)
    assert np.isfinite(ant)
    assert ant < non  # the non-anticipatory robot holds on (it reacts only once the object is gone)


def _obs(t_ns, hand, present, ee=(0.35, 0.0, 0.25), grip=0.0):
    from replay.studies.pick_and_place.scenario import OBJECTS

    q = [0.0, 0.0, 0.0, 1.0]
    v = {
        "hand/pose": np.array([*hand, *q]),
        "robot/ee_pose": np.array([*ee, *q]),
        "robot/gripper": np.array([grip]),
    }
    for k, xyz in OBJECTS.items():
        pos = np.array(xyz) if present[k] else np.array([-0.3, 0.2, 0.2])
        v[f"objects/{k}/pose"] = np.array([*pos, *q])
    return Observation(t_ns, v, {k: t_ns for k in v})


def test_reactive_fallback_retreats_and_reselects():
    from replay.studies.pick_and_place.scenario import task_description

    pipe = make_pipeline("dnf-non-anticipatory")
    ctx = Context(task_description(), {}, np.random.default_rng(0), 20_000_000)
    pipe.reset(ctx)
    rest = (-0.35, -0.3, 0.3)
    all_there = {"A": True, "B": True, "C": True}
    t, cmd = 0, None
    for _ in range(60):
        _, cmd = pipe.step(t, _obs(t, rest, all_there))
        t += 20_000_000
    assert cmd.mode == "reach"
    taken = cmd.target_id
    gone = {**all_there, taken: False}  # the person grasped the robot's object first
    _, cmd = pipe.step(t, _obs(t, rest, gone))
    assert cmd.mode == "retreat" and cmd.target_id == ""
    home = np.array(task_description()["robot_home"])
    assert np.allclose(cmd.target, home)
    modes = []
    for _ in range(100):
        t += 20_000_000
        _, cmd = pipe.step(t, _obs(t, rest, gone))
        modes.append(cmd.mode)
    assert cmd.mode == "reach" and cmd.target_id not in ("", taken)
    assert modes[0] == "retreat"


def test_pipelines_record_the_fields_and_an_intent_over_objects():
    from replay.studies.pick_and_place.scenario import task_description

    pipe = make_pipeline("dnf-anticipatory", preset="reference-code")
    pipe.reset(Context(task_description(), {}, np.random.default_rng(0), 20_000_000))
    intent, _ = pipe.step(0, _obs(0, (0.0, 0.0, 0.06), {"A": True, "B": True, "C": True}))
    for name in ("aol", "orl", "asl", "ael"):
        assert intent.debug[name].shape == (dnf.N_SAMPLES,)
    assert intent.goals == ("A", "B", "C") and intent.probs.shape == (3,)
    with pytest.raises(ValueError, match="unknown DNF preset"):
        make_pipeline("dnf-anticipatory", preset="nope").reset(
            Context(task_description(), {}, np.random.default_rng(0), 20_000_000)
        )
