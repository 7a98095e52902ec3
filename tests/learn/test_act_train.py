"""Training, checkpoints, resume and model files of the action-chunking policies (issue #8)."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from replay.learn.act import PolicyConfig  # noqa: E402
from replay.learn.act.data import feature_layout  # noqa: E402
from replay.learn.act.model_file import load_policy, policy_bytes  # noqa: E402
from replay.learn.act.train import (  # noqa: E402
    build_dataset,  # noqa: E402
    checkpoint_dir,
    chunk_errors,
    train_policy,
)
from tests.act_logs import make_logs  # noqa: E402

TINY = dict(width=32, heads=2, ff=64, enc_layers=1, dec_layers=1, cvae_layers=1, latent=8, chunk=10)
TINY.update(execute=2, force_window=10, force_horizon=10, force_proj=16, force_out=32, batch=16, lr=1e-3)


def tiny(model: str = "afc", **kw) -> PolicyConfig:
    return PolicyConfig(model, **{**TINY, **kw})


@pytest.fixture(scope="module")
def logs():
    return make_logs(4, duration_s=2.0)


def test_same_seed_gives_the_same_model_file_bytes(logs, tmp_path):
    a = train_policy(logs, tiny(), tmp_path / "a.pt", 12, seed=3, progress=False, checkpoint_every=0)
    b = train_policy(logs, tiny(), tmp_path / "b.pt", 12, seed=3, progress=False, checkpoint_every=0)
    assert (tmp_path / "a.pt").read_bytes() == (tmp_path / "b.pt").read_bytes()
    assert a["losses"] == b["losses"]
    c = train_policy(logs, tiny(), tmp_path / "c.pt", 12, seed=4, progress=False, checkpoint_every=0)
    assert c["losses"] != a["losses"]


def test_resume_from_a_mid_checkpoint_gives_the_same_final_weights(logs, tmp_path):
    whole = train_policy(logs, tiny(), tmp_path / "whole.pt", 20, seed=1, progress=False, checkpoint_every=8)
    out = tmp_path / "cut" / "m.pt"
    train_policy(logs, tiny(), out, 20, seed=1, progress=False, checkpoint_every=8)
    folder = checkpoint_dir(out)
    assert sorted(p.name for p in folder.iterdir()) == ["step-0000008.pt", "step-0000016.pt"]
    # the run "dies" after step 8: only that checkpoint and no model file remain
    (folder / "step-0000016.pt").unlink()
    out.unlink()
    r = train_policy(logs, tiny(), out, 20, seed=1, resume=True, progress=False, checkpoint_every=8)
    assert r["resumed_from"] == 8
    assert r["losses"] == whole["losses"]
    assert out.read_bytes() == (tmp_path / "whole.pt").read_bytes()
    # another seed does not resume from these checkpoints
    with pytest.raises(ValueError, match="checkpoint.*seed"):
        train_policy(logs, tiny(), out, 20, seed=2, resume=True, progress=False, checkpoint_every=8)


def test_only_the_train_split_is_used(tmp_path):
    mixed = make_logs(2, duration_s=1.0) + make_logs(1, duration_s=1.0, split="test")
    mixed[1] = mixed[1].replace(metadata={k: v for k, v in mixed[1].metadata.items() if k != "split"})
    r = train_policy(mixed, tiny("act"), tmp_path / "m.pt", 2, progress=False, checkpoint_every=0)
    assert r["logs"] == 2  # the unsplit log counts as train, the test log is left out
    with pytest.raises(ValueError, match="no training logs"):
        train_policy(mixed[2:], tiny("act"), tmp_path / "n.pt", 2, progress=False)


def test_loss_falls_and_the_model_beats_a_constant_predictor(tmp_path):
    train, held_out = make_logs(6, duration_s=3.0), make_logs(2, seed=9, duration_s=3.0)
    r = train_policy(train, tiny(), tmp_path / "m.pt", 200, seed=0, progress=False, checkpoint_every=0)
    assert r["last_loss"] < 0.2 * r["first_loss"]
    errs = chunk_errors(load_policy(tmp_path / "m.pt"), held_out, stride=3)
    # both constant chunks: the current position plus the training set's mid-range relative chunk,
    # and the current position held
    assert errs["model"] < 0.7 * min(errs["mean"], errs["hold"]), errs


@pytest.fixture(scope="module")
def model_file(logs, tmp_path_factory):
    path = tmp_path_factory.mktemp("mf") / "afc.pt"
    train_policy(logs, tiny(), path, 3, seed=0, progress=False, checkpoint_every=0)
    return path


def test_model_file_loads_with_weights_only_and_carries_the_normaliser(logs, model_file):
    raw = torch.load(model_file, weights_only=True)  # plain data: no code is unpickled
    assert raw["model_type"] == "afc" and raw["layout"] == feature_layout(tiny())
    assert raw["config"] == tiny().to_json()
    assert raw["meta"]["steps"] == 3 and len(raw["meta"]["logs"]) == 4
    p = load_policy(model_file, expect_model="afc")
    assert p.cfg == tiny() and not p.model.training
    ds = build_dataset(logs, tiny())
    for kind in ("state", "force", "action"):
        np.testing.assert_array_equal(p.normaliser.lo[kind], ds.normaliser.lo[kind])
        np.testing.assert_array_equal(p.normaliser.hi[kind], ds.normaliser.hi[kind])
    pos, future = p.predict_chunk(np.r_[0.0, 0.0, 0.1, 1, 0, 0, 0, 1, 0, 0.05, 0, 0], np.zeros((10, 6)))
    assert pos.shape == (10, 3) and future.shape == (10, 6)
    assert np.all(np.isfinite(pos)) and np.all(np.isfinite(future))


def test_another_model_type_is_refused_naming_the_file(model_file):
    with pytest.raises(ValueError, match=r"afc\.pt.*'afc'.*'act_force'"):
        load_policy(model_file, expect_model="act-force")


def test_another_feature_layout_is_refused(model_file, tmp_path):
    p = load_policy(model_file)
    layout = {**feature_layout(p.cfg), "control_hz": 100.0}
    bad = tmp_path / "layout.pt"
    bad.write_bytes(policy_bytes(p.model, p.cfg, p.normaliser, layout=layout))
    with pytest.raises(ValueError, match=r"layout\.pt: feature layout mismatch: control_hz is 100\.0"):
        load_policy(bad)
    with pytest.raises(ValueError, match=r"afc\.pt: feature layout mismatch: chunk is 10 .* 50"):
        load_policy(model_file, expect_layout={"chunk": 50})


def test_garbage_and_missing_files_are_refused(tmp_path):
    junk = tmp_path / "junk.pt"
    junk.write_bytes(b"not a model at all")
    with pytest.raises(ValueError, match=r"junk\.pt: not a policy model file"):
        load_policy(junk)
    other = tmp_path / "other.pt"
    torch.save({"weights": torch.zeros(2)}, other)
    with pytest.raises(ValueError, match=r"other\.pt: not an hrc-replay policy model file"):
        load_policy(other)
    with pytest.raises(FileNotFoundError, match=r"nope\.pt"):
        load_policy(tmp_path / "nope.pt")


def test_model_file_does_not_depend_on_where_the_logs_lie(tmp_path):
    from replay.readers.writers import write_log

    files = []
    for folder in ("a", "b/c"):
        for g in make_logs(2, duration_s=1.0):
            write_log(g, tmp_path / folder / f"{g.metadata['log_id']}.mcap")
        out = tmp_path / f"{folder.replace('/', '_')}.pt"
        train_policy(str(tmp_path / folder), tiny("act"), out, 3, progress=False, checkpoint_every=0)
        files.append(out.read_bytes())
    assert files[0] == files[1]
    assert load_policy(tmp_path / "a.pt").meta["logs"] == ["cotransport-p01-t001", "cotransport-p01-t002"]


def test_reuse_keeps_a_model_of_the_same_training_and_retrains_on_any_difference(logs, tmp_path):
    path = tmp_path / "m.pt"
    first = train_policy(logs, tiny(), path, 8, seed=1, progress=False, checkpoint_every=0, reuse=True)
    assert not first.get("reused")
    made = path.read_bytes()
    again = train_policy(logs, tiny(), path, 8, seed=1, progress=False, checkpoint_every=0, reuse=True)
    assert again["reused"] and path.read_bytes() == made
    assert (again["first_loss"], again["last_loss"]) == (first["first_loss"], first["last_loss"])
    for change in ({"steps": 9}, {"seed": 2}, {"logs": logs[:3]}):
        args = {"steps": 8, "seed": 1, "logs": logs, **change}
        res = train_policy(args["logs"], tiny(), path, args["steps"], seed=args["seed"], progress=False,
                           checkpoint_every=0, reuse=True)  # fmt: skip
        assert not res.get("reused"), change
        train_policy(logs, tiny(), path, 8, seed=1, progress=False, checkpoint_every=0)  # back as it was
