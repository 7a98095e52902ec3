"""The pick-and-place participant who watches the robot, the partner knobs, independent trials per
condition, the paper preset's definitions (kernels, AOL input, fallback at the grasp), the
questionnaire scale and the mixed model's test statistic."""

from __future__ import annotations

import numpy as np
import pytest

from replay.engine import run_closed_loop
from replay.pipelines import dnf, make_pipeline
from replay.pipelines.base import Context, Intent, Observation
from replay.studies.pick_and_place.human import (
    PARTNER_KNOBS,
    VELOCITY_WINDOW_S,
    PickAndPlaceHuman,
    participant_style,
    perceived_goal,
)
from replay.studies.pick_and_place.scenario import (
    CONTAINER,
    HAND_REST,
    MAX_S,
    OBJECTS,
    RATE_HZ,
    ROBOT_HOME,
    closed_loop_setup,
    synthesize,
)

HOMES = {k: np.array(v) for k, v in OBJECTS.items()}


def test_the_robots_goal_is_the_object_its_velocity_points_at():
    ee0 = np.array(ROBOT_HOME)
    towards_b = ee0 + 0.02 * (HOMES["B"] - ee0) / np.linalg.norm(HOMES["B"] - ee0)
    assert perceived_goal(towards_b, ee0, 0.1, False, HOMES) == "B"
    assert perceived_goal(towards_b, ee0, 0.1, True, HOMES) == ""  # carrying: no goal on the table
    assert perceived_goal(ee0 + 0.001, ee0, 0.1, False, HOMES) == ""  # 1.7 cm/s: standing still
    away = ee0 + np.array([0.02, 0.0, 0.0])  # back toward its base
    assert perceived_goal(away, ee0, 0.1, False, HOMES) == ""
    assert perceived_goal(towards_b, ee0, 0.1, False, {"A": HOMES["A"], "C": HOMES["C"]}) == ""


def _pursued(partner: dict[str, float], participant: int = 1) -> tuple[list[tuple[float, str, str]], float]:
    """The person's (time, phase, target) per tick against a robot that, from the person's first
    choice on, heads at 0.4 m/s for whatever the person goes for; and the first choice's time."""
    human = PickAndPlaceHuman(participant, 1, 0, OBJECTS, CONTAINER, HAND_REST, partner=partner)
    human.reset(None)  # the human uses no context
    ee, started, out = np.array(ROBOT_HOME), None, []
    for k in range(150):
        t_ns = k * 20_000_000
        values = {f"objects/{o}/pose": np.array([*p, 0, 0, 0, 1.0]) for o, p in OBJECTS.items()}
        values["robot/ee_pose"] = np.array([*ee, 0, 0, 0, 1.0])
        values["robot/gripper"] = np.array([0.0])
        act = human.act(t_ns, Observation(t_ns, values, {n: t_ns for n in values}))
        if act.target and started is None:
            started = t_ns / 1e9
        if act.target:
            to = HOMES[act.target] - ee
            ee = ee + to * min(1.0, 0.4 * 0.02 / max(np.linalg.norm(to), 1e-9))
        out.append((t_ns / 1e9, act.phase, act.target))
    return out, started


def test_a_watchful_person_yields_a_reaction_time_after_the_robot_heads_for_their_object():
    ticks, started = _pursued({"watchfulness": 10.0})  # capped at 1: always yields
    style = participant_style(1, 0, {"watchfulness": 10.0})
    assert style.watchfulness == 1.0
    first = next(tg for _, _, tg in ticks if tg)
    changed = next(t for t, _, tg in ticks if t > started and tg != first)
    assert style.reaction_s <= changed - started <= style.reaction_s + VELOCITY_WINDOW_S + 0.02
    # a slower observer yields later, by its longer delay
    ticks2, started2 = _pursued({"watchfulness": 10.0, "reaction": 2.0})
    first2 = next(tg for _, _, tg in ticks2 if tg)
    changed2 = next(t for t, _, tg in ticks2 if t > started2 and tg != first2)
    assert changed2 - started2 >= 2 * style.reaction_s > changed - started


def test_a_person_who_never_yields_keeps_reaching_for_their_object():
    ticks, started = _pursued({"watchfulness": 0.0}, participant=2)
    style = participant_style(2, 0)
    first = next(tg for _, _, tg in ticks if tg)
    reach_end = started + 1.15 * style.reach_s
    # no turn before the hand arrives (participant 2 makes no change of mind on this reach)
    assert all(tg == first for t, _, tg in ticks if started <= t < reach_end)
    watchful, _ = _pursued({"watchfulness": 10.0}, participant=2)
    assert any(tg not in ("", first) for t, _, tg in watchful if started <= t < reach_end)


def test_partner_knobs_are_checked_and_kept_in_the_metadata():
    with pytest.raises(ValueError, match="'patience'.*reaction, watchfulness"):
        synthesize(participant=1, trial=1, partner={"patience": 2.0}, ik=False)
    plain = synthesize(participant=1, trial=1, ik=False)
    assert "partner" not in plain.metadata
    assert "partner" not in synthesize(participant=1, trial=1, partner={}, ik=False).metadata
    slow = synthesize(participant=1, trial=1, partner={"reaction": 1.5}, ik=False)
    assert slow.metadata["partner"] == {"reaction": 1.5}
    _, human, _ = closed_loop_setup(dict(slow.metadata), 0)
    human.reset(None)
    assert human.style.reaction_s == pytest.approx(1.5 * participant_style(1, 0).reaction_s)
    from replay.scenarios import get_scenario

    assert set(get_scenario("pick-and-place").partner) == set(PARTNER_KNOBS)


def _hand(meta: dict, pipeline: str) -> np.ndarray:
    world, human, task = closed_loop_setup(meta, 0)
    world.ik = False
    run = run_closed_loop(world, human, make_pipeline(pipeline), task, RATE_HZ, 0, MAX_S, meta)
    return run.world["hand/pose"].values


def test_the_same_trial_under_the_second_condition_is_another_draw():
    log = synthesize(participant=1, trial=2, seed=0, condition="counterbalanced", ik=False)
    first, second = log.metadata["condition_order"]
    meta = dict(log.metadata)
    # the first block, and a caller that names no pipeline, re-simulate the log's own draw
    assert np.array_equal(_hand(dict(meta, closed_loop_pipeline=first), first), log["hand/pose"].values)
    assert np.array_equal(_hand(meta, first), log["hand/pose"].values)
    # the second block: the same style, a different draw of the person's randomness
    _, h1, _ = closed_loop_setup(dict(meta, closed_loop_pipeline=first), 0)
    _, h2, _ = closed_loop_setup(dict(meta, closed_loop_pipeline=second), 0)
    h1.reset(None), h2.reset(None)
    assert h1.style == h2.style and h1.block == 0 and h2.block == 1
    assert h1.start_delay != h2.start_delay
    a = _hand(dict(meta, closed_loop_pipeline=second), second)
    b = _hand(dict(meta, closed_loop_pipeline=second), second)
    assert np.array_equal(a, b)  # deterministic


def test_paper_kernels_are_exp_minus_d2_over_sigma2_and_the_codes_over_2_sigma2():
    for c in dnf.PRESETS["paper"].couplings:
        w = c.weights()
        r = (len(w) - 1) // 2
        s = int(c.sigma)
        if c.kind == "gauss" and s == c.sigma and s <= r:
            assert w[r + s] == pytest.approx(c.a * np.exp(-1.0))
    for c in dnf.PRESETS["reference-code"].couplings:
        assert c.exponent == 0.5
    c = dnf.Coupling("aol", "aol", "gauss", 2.0, 2.0)
    assert c.weights()[len(c.weights()) // 2 + 2] == pytest.approx(2.0 * np.exp(-0.5))


def test_paper_aol_input_is_a_scaled_sigmoid_of_minus_the_distance():
    paper, code = dnf.PRESETS["paper"], dnf.PRESETS["reference-code"]
    d = np.array([0.0, 0.1, 0.2, 0.4])
    a = dnf.hand_amplitude(d, paper)
    assert a[0] == pytest.approx(paper.hand_gain / 2) and np.all(np.diff(a) < 0)
    assert a == pytest.approx(paper.hand_gain / (1 + np.exp(d / paper.hand_length_m)))
    assert dnf.hand_amplitude(d, code) == pytest.approx(1 / np.maximum(d, 0.01))
    # the scaling puts both at about the same strength 20 cm from the line of objects
    assert abs(a[2] - dnf.hand_amplitude(0.2, code)) < 1.0


def _controller_after_grasp(preset: str) -> str:
    """The controller's mode one tick after the person grasped the robot's target, the object not
    yet moved from its place."""
    pipe = make_pipeline("dnf-non-anticipatory", preset=preset)
    task = {"objects": {k: list(v) for k, v in OBJECTS.items()}, "robot_home": list(ROBOT_HOME)}
    ctx = Context(task, {}, np.random.default_rng(0), 20_000_000)
    ctl = pipe.controller
    ctl.reset(ctx)
    intent = Intent(("A", "B", "C"), np.full(3, np.nan), {"ael_target": np.array([1.0])})
    values = {f"objects/{o}/pose": np.array([*p, 0, 0, 0, 1.0]) for o, p in OBJECTS.items()}
    values["robot/ee_pose"] = np.array([0.1, 0.0, 0.1, 0, 0, 0, 1.0])
    values["objects/taken"] = np.zeros(3)
    assert ctl.command(0, Observation(0, values, {}), intent).mode == "reach"
    values["objects/taken"] = np.array([0.0, 1.0, 0.0])  # the person grasped B
    return ctl.command(20_000_000, Observation(20_000_000, values, {}), intent).mode


def test_the_paper_preset_falls_back_at_the_grasp_the_reference_code_once_the_object_moved():
    assert _controller_after_grasp("paper") == "retreat"
    assert _controller_after_grasp("reference-code") == "reach"
    assert make_pipeline("dnf-anticipatory").params["fallback"] == "grasp"
    assert make_pipeline("dnf-anticipatory", preset="reference-code").params["fallback"] == "moved"
    with pytest.raises(ValueError, match="fallback"):
        make_pipeline("dnf-anticipatory", fallback="soon")


def test_the_collaboration_questionnaire_scale_loads_and_scores(tmp_path):
    from pathlib import Path

    from replay.report.questionnaire import load_answers, load_scales, summarise_answers

    fixture = Path(__file__).parents[3] / "fixtures" / "pick_and_place_survey.toml"
    scales = load_scales(fixture)
    pp = next(s for s in scales if s.name == "pp_collaboration")
    assert len(pp.items) == 8 and (pp.low, pp.high) == (1, 5)
    rows = ["participant,condition,item,score"]
    for p in range(1, 7):
        for cond, base in (("dnf-anticipatory", 4), ("dnf-non-anticipatory", 2)):
            for i, item in enumerate(pp.items):
                rows.append(f"{p},{cond},{item},{base + (i * p + (base == 2) * i) % 2}")
    (tmp_path / "answers.csv").write_text("\n".join(rows) + "\n")
    summary = summarise_answers(load_answers(tmp_path / "answers.csv"), scales)
    scale = summary["scales"]["pp_collaboration"]
    means = {c["pipeline"]: c["mean"] for c in scale["cells"]}
    # the scale is the mean of its eight items: base, plus half an item point or less
    assert 4 <= means["dnf-anticipatory"] <= 4.5 and 2 <= means["dnf-non-anticipatory"] <= 2.5
    assert scale["items"] == list(pp.items) and scale["test"]["stars"] in ("*", "**", "***")


def test_the_mixed_model_section_says_its_tests_are_wald_z(tmp_path):
    import pandas as pd

    from replay.report.mixed import mixed_model_section

    rng = np.random.default_rng(1)
    rows = [
        {
            "metric": f"pp_idle_time_{a}",
            "pipeline": c,
            "participant": p,
            "trial": t,
            "value": 1 + rng.normal(),
        }
        for p in range(1, 6)
        for t in range(1, 4)
        for c in ("dnf-anticipatory", "dnf-non-anticipatory")
        for a in ("human", "robot")
    ]
    pd.DataFrame(rows).to_parquet(tmp_path / "metrics.parquet")
    spec = {"metrics": {"human": "pp_idle_time_human", "robot": "pp_idle_time_robot"}, "factor": "agent"}
    text = "\n".join(mixed_model_section(tmp_path, spec))
    assert "Wald z" in text and "Satterthwaite" in text and "| term | b | SE | z | p |" in text
