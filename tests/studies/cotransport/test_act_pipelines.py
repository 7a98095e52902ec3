"""The act, act-force and afc pipelines over logs, and `replay train-policy` (issue #8)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("torch")

from typer.testing import CliRunner  # noqa: E402

from replay.cli import app  # noqa: E402
from replay.engine import run_open_loop  # noqa: E402
from replay.learn.act import PolicyConfig  # noqa: E402
from replay.learn.act.data import frames_from_log  # noqa: E402
from replay.learn.act.model_file import load_policy  # noqa: E402
from replay.learn.act.train import train_policy  # noqa: E402
from replay.pipelines import make_pipeline, pipelines  # noqa: E402
from replay.pipelines.cotransport import ensemble_weights  # noqa: E402
from tests.act_logs import make_log, make_logs  # noqa: E402

TINY = dict(width=32, heads=2, ff=64, enc_layers=1, dec_layers=1, cvae_layers=1, latent=8, chunk=10)
TINY.update(execute=2, force_window=10, force_horizon=10, force_proj=16, force_out=32, batch=16, lr=1e-3)
CHUNK, EXECUTE = 10, 2


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    d = tmp_path_factory.mktemp("policies")
    logs = make_logs(3, duration_s=2.0)
    out = {}
    for kind in ("act", "act_force", "afc"):
        out[kind] = d / f"{kind}.pt"
        train_policy(
            logs, PolicyConfig(kind, **TINY), out[kind], 30, seed=0, progress=False, checkpoint_every=0
        )
    return out


@pytest.fixture(scope="module")
def log():
    return make_log(5, trial=7, duration_s=2.0, split="test")


def test_registered_with_their_parameters():
    known = pipelines()
    for name in ("act", "act-force", "afc"):
        assert known[name].inputs == ("robot/wrench", "robot/state")
        assert known[name].params() == {"model": "", "ensemble": 0, "execute": 0}


def test_afc_ens_is_afc_with_ensembling(models, log):
    ens = make_pipeline("afc-ens", model=str(models["afc"]))
    assert ens.name == "afc-ens" and ens.params["ensemble"] == 1
    a = run_open_loop(log, ens, rate_hz=50.0).outputs["command/target"].values
    b = _outputs(log, "afc", models["afc"], ensemble=1)["command/target"].values
    np.testing.assert_array_equal(a, b)
    c = _outputs(log, "afc", models["afc"])["command/target"].values
    assert not np.array_equal(a, c)


def _outputs(log, name, model, **kw):
    run = run_open_loop(log, make_pipeline(name, model=str(model), **kw), rate_hz=50.0)
    return run.outputs


def test_open_loop_targets_and_replanning_cadence(models, log):
    out = _outputs(log, "afc", models["afc"])
    target = out["command/target"].values
    assert target.shape == (101, 3) and np.all(np.isfinite(target))
    plan = out["debug/plan"].values
    assert plan.shape[1] == 3 * CHUNK
    assert out["debug/future_force"].values.shape[1] == 6 * CHUNK
    changes = np.flatnonzero(np.any(np.diff(plan, axis=0) != 0, axis=1)) + 1
    np.testing.assert_array_equal(changes, np.arange(EXECUTE, 101, EXECUTE))  # a new chunk every 2 ticks
    # each tick executes the next row of the active chunk
    for i in range(0, 12):
        np.testing.assert_array_equal(target[i], plan[i].reshape(CHUNK, 3)[i % EXECUTE])
    # execute=5 overrides the model's own cadence
    plan5 = _outputs(log, "afc", models["afc"], execute=5)["debug/plan"].values
    changes5 = np.flatnonzero(np.any(np.diff(plan5, axis=0) != 0, axis=1)) + 1
    np.testing.assert_array_equal(changes5, np.arange(5, 101, 5))


def test_inputs_are_the_causally_filtered_frames(models, log):
    """The pipeline's chunk at a re-plan tick is the policy's on the offline causal frames."""
    policy = load_policy(models["act_force"])
    out = _outputs(log, "act-force", models["act_force"])
    fr = frames_from_log(log, policy.cfg, zero_phase=False)
    plan = out["debug/plan"].values
    for k in (0, 4, 30, 80):
        hist = fr["force"][np.maximum(np.arange(k - 9, k + 1), 0)]
        pos, _ = policy.predict_chunk(fr["state"][k], hist)
        np.testing.assert_allclose(plan[k].reshape(CHUNK, 3), pos, atol=1e-9)


def test_ensembling_changes_the_output_and_is_the_weighted_mean(models, log):
    plain = _outputs(log, "act", models["act"])["command/target"].values
    out = _outputs(log, "act", models["act"], ensemble=1)
    target, plan = out["command/target"].values, out["debug/plan"].values
    changes = np.flatnonzero(np.any(np.diff(plan, axis=0) != 0, axis=1)) + 1
    np.testing.assert_array_equal(changes, np.arange(1, 101))  # re-plans every tick
    assert not np.allclose(plain, target)
    i = 25  # every chunk planned at ticks 16..25 covers tick 25's next frame
    preds = np.stack([plan[p].reshape(CHUNK, 3)[i - p] for p in range(i - CHUNK + 1, i + 1)])
    w = np.exp(-0.01 * np.arange(CHUNK))  # i = 0: the oldest prediction
    np.testing.assert_allclose(target[i], (w[:, None] * preds).sum(0) / w.sum(), rtol=1e-12)
    np.testing.assert_allclose(
        ensemble_weights(3), np.exp(-0.01 * np.arange(3)) / np.exp(-0.01 * np.arange(3)).sum()
    )
    np.testing.assert_array_equal(target[0], plan[0].reshape(CHUNK, 3)[0])  # one chunk: itself


def test_refusals(models, log):
    with pytest.raises(ValueError, match=r"act\.pt: the file holds model type 'act', but 'afc'"):
        make_pipeline("afc", model=str(models["act"]))
    with pytest.raises(ValueError, match="afc needs model=PATH"):
        make_pipeline("afc")
    with pytest.raises(ValueError, match="ensemble is 0"):
        make_pipeline("act", model=str(models["act"]), ensemble=2)
    with pytest.raises(ValueError, match=r"execute must lie in 1\.\.10"):
        make_pipeline("act", model=str(models["act"]), execute=11)
    with pytest.raises(ValueError, match="50 Hz"):
        run_open_loop(log, make_pipeline("act", model=str(models["act"])), rate_hz=100.0)
    with pytest.raises(FileNotFoundError, match="missing.pt"):
        make_pipeline("act", model="missing.pt")


def test_cli_train_policy_end_to_end(tmp_path):
    from replay.readers.writers import write_log

    for g in make_logs(2, duration_s=1.0):
        write_log(g, tmp_path / "logs" / f"{g.metadata['log_id']}.mcap")
    out = tmp_path / "afc.pt"
    args = ["train-policy", "--model", "afc", "--logs", str(tmp_path / "logs"), "--out", str(out)]
    args += ["--steps", "4", "--seed", "1", "--no-progress", "--width", "32", "--heads", "2", "--ff", "64"]
    args += ["--enc-layers", "1", "--dec-layers", "1", "--chunk", "10", "--execute", "2", "--batch", "8"]
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    assert "wrote" in res.output and "4 steps on 2 logs" in res.output
    p = make_pipeline("afc", model=str(out))
    assert p.params["execute"] == 2
    target = run_open_loop(make_log(3, duration_s=0.5), p, rate_hz=50.0).outputs["command/target"].values
    assert np.all(np.isfinite(target))
    bad = CliRunner().invoke(app, [*args[:2], "transformer", *args[3:]])
    assert bad.exit_code == 2 and "unknown policy model 'transformer'" in bad.output
    nologs = CliRunner().invoke(app, [*args[:4], str(tmp_path / "none"), *args[5:]])
    assert nologs.exit_code == 2 and "no logs found" in nologs.output


def test_closed_loop_with_the_cotransport_world_is_reproducible(models):
    cot = pytest.importorskip("replay.studies.cotransport.scenario")
    from replay.engine import run_closed_loop

    meta = cot.synthesize(1, 101, 0, "plan").metadata

    def once():
        world, human, task = cot.closed_loop_setup(meta, 0)
        p = make_pipeline("afc", model=str(models["afc"]))
        return run_closed_loop(world, human, p, task, rate_hz=50.0, seed=3, max_s=1.0, metadata=meta)

    a, b = once(), once()
    target = a.outputs["command/target"].values
    assert len(target) == 51 and np.all(np.isfinite(target))
    np.testing.assert_array_equal(target, b.outputs["command/target"].values)
    np.testing.assert_array_equal(a.world["robot/state"].values, b.world["robot/state"].values)


def test_a_model_with_images_reads_the_camera(tmp_path):
    logs = [make_log(0, trial=t, duration_s=1.0, images=True) for t in (1, 2)]
    cfg = PolicyConfig("afc", **TINY, image_encoder="small-cnn", image_shape=(24, 24))
    path = tmp_path / "afc-img.pt"
    train_policy(logs, cfg, path, 3, progress=False, checkpoint_every=0)
    p = make_pipeline("afc", model=str(path))
    assert p.inputs == ("robot/wrench", "robot/state", "camera/top")
    log = make_log(4, duration_s=1.0, images=True)
    target = run_open_loop(log, p, rate_hz=50.0).outputs["command/target"].values
    assert np.all(np.isfinite(target))
    with pytest.raises(ValueError, match="camera/top"):  # training logs without a camera
        train_policy(make_logs(1, duration_s=1.0), cfg, tmp_path / "x.pt", 1, progress=False)
