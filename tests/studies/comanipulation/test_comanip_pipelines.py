"""The co-manipulation robot (issue #5): admittance, direction estimation, the potential field,
conflict handling, the four pipelines, and their vectorised path equal to the step path."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest

from replay.engine import run_open_loop
from replay.log import WRENCH_COLUMNS, Log, Stream
from replay.pipelines import make_pipeline, pipelines
from replay.pipelines.admittance import (
    B_A,
    CD,
    CP,
    DEFAULT_WORKSPACE,
    M_A,
    WH,
    ConflictController,
    ControllerParams,
    DirectionEstimator,
    admittance_step,
    attractive_force,
    attractive_potential,
    ray_to_boundary,
)
from replay.studies.comanipulation.scenario import synthesize

DT = 0.008
P = ControllerParams()
NAMES = ("comanip-ml", "comanip-rb", "comanip-unyielding", "comanip-passive")


# -- admittance -----------------------------------------------------------------------------


def test_admittance_step_response_is_that_of_one_over_ms_plus_b():
    """A constant 12 N on a passive robot: v(t) = F/b_A (1 - exp(-t b_A/m_A)), the steady
    velocity F/b_A and the time constant m_A/b_A = 54 ms."""
    ctl = ConflictController(P, DT, estimate=False, resolve=False)
    f = 12.0
    v = np.array([ctl.tick(f, 0.0, 0.5, 0.0, -1)[0] for _ in range(250)])
    t = (np.arange(250) + 1) * DT  # each tick's command is the velocity at the tick's end
    np.testing.assert_allclose(v, f / B_A * (1 - np.exp(-t * B_A / M_A)), rtol=1e-9)
    assert v[-1] == pytest.approx(f / B_A, rel=1e-9)
    tau = np.interp(1 - math.exp(-1), v / (f / B_A), t)
    assert tau == pytest.approx(M_A / B_A, abs=0.002)
    # the exact update is stable for any damping, e.g. 100 times b_A
    assert admittance_step(0.0, f, M_A, 100 * B_A, DT) == pytest.approx(f / (100 * B_A), rel=1e-6)


def test_the_passive_pipeline_renders_the_admittance_on_a_log():
    t = np.arange(0, 2_000_000_000, 1_000_000, dtype=np.int64)
    f = np.zeros((len(t), 6))
    f[:, 1] = 6.0
    pose = np.tile([0.55, 0.0, 0.2, 0, 0, 0, 1.0], (len(t[::8]), 1))
    log = Log.from_streams(
        [
            Stream("human/wrench", t, f, WRENCH_COLUMNS),
            Stream("robot/wrench", t, np.zeros_like(f), WRENCH_COLUMNS),
            Stream("object/pose", t[::8], pose, ("x", "y", "z", "qx", "qy", "qz", "qw")),
        ]
    )
    run = run_open_loop(log, make_pipeline("comanip-passive"), rate_hz=125.0)
    vy = run.outputs["command/twist"].values[:, 1]
    assert vy[-1] == pytest.approx(6.0 / B_A, rel=1e-6)
    assert np.all(run.outputs["command/wrench"].values == 0.0)
    assert np.isnan(run.outputs["command/target"].values).all()
    assert np.all(run.outputs["debug/damping"].values == B_A)


# -- the attractive field -------------------------------------------------------------------


def test_attractive_force_vanishes_at_the_target_points_to_it_and_is_minus_the_gradient():
    tx, ty = 0.55, 0.40
    assert attractive_force(tx, ty, tx, ty, P.k_att, P.f_att_max) == (0.0, 0.0)
    assert attractive_potential(tx, ty, tx, ty, P.k_att, P.f_att_max) == 0.0
    rng = np.random.default_rng(0)
    h = 1e-6
    for x, y in rng.uniform([0.3, -0.4], [0.8, 0.4], size=(50, 2)):
        fx, fy = attractive_force(x, y, tx, ty, P.k_att, P.f_att_max)
        d = math.hypot(tx - x, ty - y)
        # toward the target, k d near it, capped far away
        assert (fx * (tx - x) + fy * (ty - y)) / (math.hypot(fx, fy) * d) == pytest.approx(1.0)
        assert math.hypot(fx, fy) == pytest.approx(min(P.k_att * d, P.f_att_max))
        u = lambda a, b: attractive_potential(a, b, tx, ty, P.k_att, P.f_att_max)  # noqa: E731
        gx = (u(x + h, y) - u(x - h, y)) / (2 * h)
        gy = (u(x, y + h) - u(x, y - h)) / (2 * h)
        assert (fx, fy) == pytest.approx((-gx, -gy), abs=1e-5)


# -- direction estimation -------------------------------------------------------------------


def test_the_ray_meets_the_workspace_boundary():
    ws = DEFAULT_WORKSPACE  # x 0.30..0.80, y -0.40..0.40
    assert ray_to_boundary(0.55, 0.0, 0.0, 1.0, ws) == pytest.approx((0.55, 0.40))
    assert ray_to_boundary(0.55, 0.0, -1.0, 0.0, ws) == pytest.approx((0.30, 0.0))
    u = 1 / math.sqrt(2)
    assert ray_to_boundary(0.55, 0.0, u, -u, ws) == pytest.approx((0.80, -0.25))
    assert ray_to_boundary(0.55, 0.0, -u, u, ws) == pytest.approx((0.30, 0.25))  # training E
    assert ray_to_boundary(0.55, 0.30, 0.6, 0.8, ws) == pytest.approx((0.625, 0.40))


def test_direction_estimation_takes_a_steady_push_and_refuses_an_unsteady_one():
    rng = np.random.default_rng(1)
    n = int(round(0.16 / DT))
    assert n == 20
    est = DirectionEstimator(n, P.mad_max_n, P.f_min_n)
    for _ in range(n):
        assert est.estimate() is None  # the buffer is not full yet
        est.push(6.0 + rng.normal(0, 0.3), 8.0 + rng.normal(0, 0.3))
    ux, uy = est.estimate()
    assert math.atan2(uy, ux) == pytest.approx(math.atan2(8, 6), abs=0.03)
    for k in range(n):  # the same mean, scattered: a high deviation
        est.push(6.0 + 4 * math.cos(k), 8.0 + 4 * math.sin(k))
    assert est.estimate() is None
    for _ in range(n):  # steady but too weak to have a direction
        est.push(1.0, 1.0)
    assert est.estimate() is None


def test_a_steady_push_gives_the_robot_the_rays_target():
    ctl = ConflictController(P, DT, estimate=True, resolve=True)
    for _ in range(19):
        ctl.tick(0.0, 8.0, 0.55, 0.0, WH)
        assert ctl.target is None and ctl.mode == "idle"
    ctl.tick(0.0, 8.0, 0.55, 0.0, WH)
    assert ctl.mode == "lead" and ctl.target == pytest.approx((0.55, 0.40))


# -- conflict handling ----------------------------------------------------------------------


def leading(resolve=True):
    """A controller leading toward (0.55, 0.40) at full field strength, the box at rest far away."""
    ctl = ConflictController(P, DT, estimate=True, resolve=resolve)
    for _ in range(20 + int(P.ramp_s / DT) + int(P.settle_s / DT) + 2):
        ctl.tick(0.0, 8.0, 0.55, 0.0, WH)
    assert ctl.mode == "lead" and ctl.gain == 1.0
    ctl.vx = ctl.vy = 0.0
    return ctl


def test_on_cd_the_attractive_force_ramps_to_zero_and_a_new_target_is_estimated():
    ctl = leading()
    f = []
    while ctl.mode != "idle" and len(f) < 100:
        f.append(ctl.tick(0.0, 0.0, 0.55, 0.0, CD)[3])
        ctl.vx = ctl.vy = 0.0  # keep the box still: the field alone is visible
    f = np.array(f)
    assert f[0] == pytest.approx(P.f_att_max * (1 - DT / P.ramp_s))
    assert np.all(np.diff(f[:-1]) < 0) and f[-1] == 0.0  # a ramp, not a step
    assert len(f) == pytest.approx(P.ramp_s / DT, abs=1)
    assert ctl.target is None and ctl.b == B_A
    # the robot follows passively and re-estimates from the human's new push
    for _ in range(19):
        vx, vy, frx, fry = ctl.tick(-8.0, 0.0, 0.55, 0.0, CD)
        assert (frx, fry) == (0.0, 0.0) and vx < 0
    ctl.tick(-8.0, 0.0, 0.55, 0.0, CD)  # a full buffer of the new push
    assert ctl.target == pytest.approx((0.30, 0.0)) and ctl.mode == "lead"


def test_on_cp_the_damping_ramps_up_and_is_restored_after_the_box_moved_away():
    ctl = leading()
    n_ramp = int(round(P.ramp_s / DT))
    b = []
    for _ in range(n_ramp + 30):
        ctl.tick(0.0, 0.0, 0.55, 0.30, CP)
        b.append(ctl.b)
    b = np.array(b)
    assert np.all(np.diff(b[:n_ramp]) > 0) and b[n_ramp - 1] == pytest.approx(P.b_cp)
    assert np.all(b[n_ramp:] == P.b_cp) and ctl.mode == "hold-cp" and ctl.target is None
    # with the damping up, a push moves the box more slowly, and F_R is the extra damping
    ctl.vx, ctl.vy = 0.0, 0.05
    vx, vy, frx, fry = ctl.tick(0.0, 0.0, 0.55, 0.30, WH)
    assert fry == pytest.approx(-(P.b_cp - B_A) * 0.05) and frx == 0.0
    # moved less than restore_m away: still braking; then more: the damping ramps back
    ctl.tick(0.0, 0.0, 0.55, 0.30 + 0.9 * P.restore_m, WH)
    assert ctl.b == P.b_cp
    after = []
    for _ in range(n_ramp + 2):
        ctl.tick(0.0, 0.0, 0.55, 0.30 + 1.1 * P.restore_m, WH)
        after.append(ctl.b)
    assert ctl.mode == "idle" and np.all(np.diff(after[:n_ramp]) < 0) and after[-1] == B_A


def test_conflicts_are_acted_on_only_once_the_field_has_settled():
    ctl = ConflictController(P, DT, estimate=True, resolve=True)
    for _ in range(20):
        ctl.tick(0.0, 8.0, 0.55, 0.0, CD)
    for _ in range(int(P.ramp_s / DT)):  # ramping in: a CD is ignored
        ctl.tick(0.0, 8.0, 0.55, 0.0, CD)
        assert ctl.mode == "lead"
    for _ in range(int(P.settle_s / DT) + 2):
        ctl.tick(0.0, 8.0, 0.55, 0.0, CD)
    assert ctl.mode == "yield-cd"


def test_the_unyielding_robot_ignores_conflicts_and_keeps_a_fixed_target():
    ctl = leading(resolve=False)
    for _ in range(200):
        ctl.tick(0.0, -20.0, 0.55, 0.2, CD)
    assert ctl.mode == "lead" and ctl.gain == 1.0 and ctl.target == pytest.approx((0.55, 0.40))
    fixed = ConflictController(P, DT, estimate=True, resolve=False, fixed_target=(0.30, 0.25))
    assert fixed.tick(0.0, 1.0, 0.55, 0.0, WH)[2:] == (0.0, 0.0) and fixed.mode == "wait"
    fixed.tick(0.0, 5.0, 0.55, 0.0, WH)  # the human starts: so does the robot
    assert fixed.mode == "lead"
    for _ in range(200):
        fixed.tick(0.0, 5.0, 0.30, 0.25, CP)  # even at its target it stays there
    assert fixed.target == (0.30, 0.25)


# -- the pipelines --------------------------------------------------------------------------


def test_the_four_pipelines_are_registered_with_their_parameters():
    known = pipelines()
    assert set(NAMES) <= set(known)
    assert known["comanip-ml"].params()["model"] == "" and known["comanip-ml"].params()["vote"] == 0
    assert known["comanip-rb"].params()["rules"] == ""
    for name in NAMES:
        e = known[name]
        assert e.inputs == ("human/wrench", "object/pose", "robot/wrench")
        assert e.params()["m_a"] == M_A and e.params()["b_a"] == B_A and e.params()["b_cp"] == P.b_cp
    pipe = make_pipeline("comanip-passive", b_a=80.0)
    assert pipe.params["b_a"] == 80.0
    with pytest.raises(ValueError, match="has no parameter"):
        make_pipeline("comanip-passive", model="x")


def test_comanip_ml_needs_a_model_file(tmp_path):
    with pytest.raises(ValueError, match="model=PATH"):
        make_pipeline("comanip-ml")
    with pytest.raises(FileNotFoundError, match="no such model file"):
        make_pipeline("comanip-ml", model=str(tmp_path / "missing.skops"))


@pytest.fixture(scope="module")
def model_path(tmp_path_factory):
    """A small Random Forest trained on three training trials' ticks (WH, CP, CD)."""
    from sklearn.ensemble import RandomForestClassifier

    from replay.features import FEATURE_NAMES, feature_table
    from replay.learn.model_io import save_model

    table = pd.concat([feature_table(synthesize(2, t, seed=0), per="tick") for t in (1, 5, 9, 13)])
    table = table[table.label != ""]
    X = table[list(FEATURE_NAMES)].to_numpy()
    y = table.label.map({"WH": 0, "CD": 1, "CP": 2}).to_numpy()
    rf = RandomForestClassifier(n_estimators=8, max_depth=6, random_state=0).fit(X, y)
    return str(save_model(tmp_path_factory.mktemp("model") / "rf.skops", rf, FEATURE_NAMES))


@pytest.fixture(scope="module")
def test_logs():
    """A testing trial with a resolving robot (many conflicts, yields, re-estimates) and a
    training trial with the unyielding one."""
    return [synthesize(3, 4, seed=0, condition="test:comanip-rb"), synthesize(1, 13, seed=0)]


def configs(model_path, tmp_path):
    rules = tmp_path / "rules.json"
    rules.write_text(json.dumps({"negotiation_wh": 0.8, "team_wh": 0.9, "negotiation_cd": 0.3}))
    # thresholds inside the features' range on these logs, so that the robot goes through its states
    sharp = tmp_path / "sharp.json"
    sharp.write_text(json.dumps({"negotiation_wh": 0.999, "team_wh": 0.9995, "negotiation_cd": 0.99}))
    return [
        ("comanip-rb", {"rules": str(sharp)}),
        ("comanip-ml", {"model": model_path}),
        ("comanip-ml", {"model": model_path, "vote": 5}),
        ("comanip-rb", {}),
        ("comanip-rb", {"rules": str(rules), "vote": 3}),
        ("comanip-unyielding", {}),
        ("comanip-passive", {}),
    ]


@pytest.mark.parametrize("rate", [125.0, 100.0])
def test_vectorised_path_equals_step_path(model_path, test_logs, tmp_path, rate):
    for name, params in configs(model_path, tmp_path):
        for log in test_logs:
            fast = run_open_loop(log, make_pipeline(name, **params), rate_hz=rate, vectorised=True)
            slow = run_open_loop(log, make_pipeline(name, **params), rate_hz=rate, vectorised=False)
            assert fast.outputs == slow.outputs, (name, params, log.metadata["log_id"])
            if params.get("rules", "").endswith("sharp.json") and log is test_logs[0]:
                # the controller really went through its states on this log
                targets = fast.outputs["command/target"].values[:, 1]
                assert len(np.unique(targets[np.isfinite(targets)])) > 2
                assert len(np.unique(fast.outputs["debug/damping"].values)) > 2


def test_open_loop_on_a_log_gives_the_pattern_and_the_command(model_path):
    log = synthesize(2, 13, seed=0)  # one of the model's training trials
    run = run_open_loop(log, make_pipeline("comanip-ml", model=model_path), rate_hz=125.0)
    out = run.outputs
    n = len(out["command/twist"])
    assert n == pytest.approx((log.end_ns - log.start_ns) / 8e6, abs=2)
    for name in ("debug/pattern", "debug/pattern_raw", "debug/damping", "command/wrench", "command/target"):
        assert len(out[name]) == n
    assert out["debug/features"].values.shape == (n, 30)
    pattern = out["debug/pattern"].values[:, 0]
    truth = np.interp(out["debug/pattern"].t_ns, log["truth/pattern"].t_ns, log["truth/pattern"].values[:, 0])
    labelled = truth >= 0
    assert set(np.unique(pattern)) <= {0.0, 1.0, 2.0}
    # open loop computes the features the model was trained on: it recognises its own training trial
    assert np.mean(pattern[labelled] == truth[labelled]) > 0.7
    # the robot's target on this log has a name where it is a parking location
    ids = out["command/target_id"].values[:, 0]
    goals = run.outputs.metadata["goals"]
    assert {goals[int(i)] for i in ids if i >= 0} <= set(goals)


def test_rules_files_set_the_thresholds(tmp_path, test_logs):
    from replay.learn.rules import RuleClassifier

    js, toml = tmp_path / "r.json", tmp_path / "r.toml"
    js.write_text(json.dumps({"negotiation_wh": 0.2, "team_wh": 0.2, "negotiation_cd": 0.1}))
    toml.write_text("negotiation_wh = 0.2\nteam_wh = 0.2\nnegotiation_cd = 0.1\n")
    saved = RuleClassifier(negotiation_wh=0.2, team_wh=0.2, negotiation_cd=0.1).save_json(tmp_path / "s.json")
    log = test_logs[1]
    runs = [
        run_open_loop(log, make_pipeline("comanip-rb", rules=str(p)), rate_hz=125.0).outputs["debug/pattern"]
        for p in (js, toml, saved)
    ]
    default = run_open_loop(log, make_pipeline("comanip-rb"), rate_hz=125.0).outputs["debug/pattern"]
    assert runs[0] == runs[1] == runs[2] and runs[0] != default
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"speed": 1}))
    with pytest.raises(ValueError, match="not a table of rule thresholds"):
        make_pipeline("comanip-rb", rules=str(bad))


def test_comanip_rb_variant_picks_the_thesis_rules(tmp_path, test_logs):
    """variant=thesis takes the study's WH thresholds (0.90/0.95) from rules_thesis or, with no
    file, as declared; variant=fitted the fitted file; a wrong file or name is refused."""
    from replay.learn.rules import RuleClassifier

    fitted = RuleClassifier(negotiation_wh=0.2, team_wh=0.2, negotiation_cd=0.1).save_json(
        tmp_path / "f.json"
    )
    thesis = RuleClassifier(variant="thesis", negotiation_cd=0.1, derive=False)
    thesis.fit(np.zeros((1, 30)), ["WH"])  # fitted without deriving: the thesis's WH thresholds
    path = thesis.save_json(tmp_path / "t.json")
    log = test_logs[1]

    def pattern(**kw):
        return run_open_loop(log, make_pipeline("comanip-rb", **kw), rate_hz=125.0).outputs["debug/pattern"]

    a = pattern(rules=str(fitted), rules_thesis=str(path), variant="thesis")
    b = pattern(variant="thesis", rules_thesis=str(path))
    c = pattern(rules=str(fitted), rules_thesis=str(path))  # the default variant: fitted
    assert a == b and a != c and c == pattern(rules=str(fitted))
    assert make_pipeline("comanip-rb", variant="thesis").params["variant"] == "thesis"
    with pytest.raises(ValueError, match="holds 'fitted' rules, not the thesis's"):
        make_pipeline("comanip-rb", variant="thesis", rules_thesis=str(fitted))
    with pytest.raises(ValueError, match="variant must be one of fitted, thesis"):
        make_pipeline("comanip-rb", variant="mine")


def test_comanip_ml_deploys_the_15_feature_model(model_path, tmp_path, test_logs):
    """features=force deploys model_force, a model of the 15 force features, fed from the same 30."""
    from sklearn.ensemble import RandomForestClassifier

    from replay.features import FEATURE_NAMES, FORCE_FEATURE_NAMES, feature_table
    from replay.learn.model_io import save_model

    table = pd.concat([feature_table(synthesize(2, t, seed=0), per="tick") for t in (1, 5, 9, 13)])
    table = table[table.label != ""]
    y = table.label.map({"WH": 0, "CD": 1, "CP": 2}).to_numpy()
    rf15 = RandomForestClassifier(n_estimators=8, max_depth=6, random_state=0)
    rf15.fit(table[list(FORCE_FEATURE_NAMES)].to_numpy(), y)
    force = str(save_model(tmp_path / "rf15.skops", rf15, FORCE_FEATURE_NAMES))
    log = test_logs[1]
    full = run_open_loop(log, make_pipeline("comanip-ml", model=model_path, model_force=force), rate_hz=125.0)
    red = run_open_loop(
        log, make_pipeline("comanip-ml", model=model_path, model_force=force, features="force"), rate_hz=125.0
    )
    assert red.outputs["debug/pattern_raw"] != full.outputs["debug/pattern_raw"]  # another model ran
    x = red.outputs["debug/features"].values  # still the 30 features, the model takes its 15
    idx = [FEATURE_NAMES.index(n) for n in FORCE_FEATURE_NAMES]
    assert np.array_equal(
        red.outputs["debug/pattern_raw"].values[:, 0], rf15.predict(x[:, idx]).astype(float)
    )
    with pytest.raises(ValueError, match="model_force=PATH"):
        make_pipeline("comanip-ml", model=model_path, features="force")
    with pytest.raises(ValueError, match="does not take the 15 force features"):
        make_pipeline("comanip-ml", model_force=model_path, features="force")
    with pytest.raises(ValueError, match="features must be one of all, force"):
        make_pipeline("comanip-ml", model=model_path, features="torque")


def test_the_training_table_holds_the_features_the_robot_computes(test_logs):
    """What the classifiers are trained on (``feature_table`` of the logs' ``robot/wrench``, the
    wrist sensor's reading) is, bit for bit, what the pipeline computes at each tick from the same
    streams, on a training trial and on a testing trial."""
    from replay.features import FEATURE_NAMES, feature_table

    for log in test_logs:
        out = run_open_loop(log, make_pipeline("comanip-rb"), rate_hz=125.0).outputs["debug/features"]
        table = feature_table(log, per="tick")
        assert np.array_equal(out.t_ns, table["start_ns"].to_numpy())
        assert np.array_equal(out.values, table[list(FEATURE_NAMES)].to_numpy(), equal_nan=True)
