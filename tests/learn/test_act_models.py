"""The three action-chunking policies (issue #8) at a tiny configuration: shapes, masking,
the latent at inference, the losses, learning a toy task, determinism, force dependence."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from replay.learn.act.config import PolicyConfig  # noqa: E402
from replay.learn.act.layers import force_time_weights, kl_divergence, weighted_smooth_l1  # noqa: E402
from replay.learn.act.models import (  # noqa: E402
    build_model,
    deterministic,
    make_optimizer,
    param_groups,
)
from replay.learn.act.models import random_batch as _random_batch  # noqa: E402

MODELS = ("act", "act_force", "afc")
TINY = dict(
    width=32,
    heads=2,
    ff=64,
    enc_layers=1,
    dec_layers=1,
    cvae_layers=1,
    chunk=10,
    execute=5,
    force_window=10,
    force_horizon=10,
    force_proj=16,
    force_out=32,
    dropout=0.0,
    lr=1e-3,
)


def tiny(model: str, **kw) -> PolicyConfig:
    return PolicyConfig(model=model, **(TINY | kw))


def random_batch(cfg: PolicyConfig, b: int = 4, seed: int = 0) -> dict:
    return _random_batch(cfg, b, seed)


@pytest.mark.parametrize("images", [False, True])
@pytest.mark.parametrize("name", MODELS)
def test_shapes_with_and_without_images(name: str, images: bool) -> None:
    kw = dict(image_encoder="small-cnn", image_shape=(24, 24)) if images else {}
    cfg = tiny(name, **kw)
    torch.manual_seed(0)
    model = build_model(cfg)
    batch = random_batch(cfg, b=3)
    out = model(batch)
    expect = {"loss", "l1", "kl"} | ({"force"} if name == "afc" else set())
    assert set(out) == expect
    assert all(v.ndim == 0 and torch.isfinite(v) for v in out.values())
    actions, future = model.predict(batch["state"], batch["force"], batch.get("images"))
    assert actions.shape == (3, 10, 3)
    assert future is None if name != "afc" else future.shape == (3, 10, 6)
    assert model.training  # predict restores the training flag
    if images:
        with pytest.raises(ValueError, match="images"):
            model.predict(batch["state"], batch["force"])


@pytest.mark.parametrize("name", MODELS)
def test_padded_steps_do_not_enter_the_loss(name: str) -> None:
    cfg = tiny(name)
    torch.manual_seed(1)
    model = build_model(cfg)
    batch = random_batch(cfg)
    batch["is_pad"][:, 6:] = True
    batch["is_pad"][0, 3:] = True
    batch["future_pad"][:, 7:] = True

    def loss(b: dict) -> torch.Tensor:
        torch.manual_seed(5)  # the same reparameterisation noise for both calls
        return model(b)["loss"]

    base = loss(batch)
    changed = {k: v.clone() for k, v in batch.items()}
    changed["actions"][batch["is_pad"]] = float("nan")
    changed["future_force"][batch["future_pad"]] = -3.0
    assert torch.equal(loss(changed), base)
    loss(changed).backward()
    assert all(torch.isfinite(p.grad).all() for p in model.parameters() if p.grad is not None)
    # and a kept step does count
    changed["actions"][1, 0] += 1.0
    assert not torch.equal(loss(changed), base)


def test_kl_is_zero_only_at_the_prior() -> None:
    zero = torch.zeros(2, 4)
    assert kl_divergence(zero, zero).item() == 0.0
    mu = torch.tensor([[1.0, 0.0], [0.0, 0.0]])
    logvar = torch.tensor([[0.0, 0.0], [np.log(2.0), 0.0]])
    # per row: 0.5·Σ(mu² + σ² − 1 − log σ²); batch mean
    hand = (0.5 * 1.0 + 0.5 * (2.0 - 1.0 - np.log(2.0))) / 2
    assert kl_divergence(mu, logvar).item() == pytest.approx(hand, rel=1e-6)


@pytest.mark.parametrize("name", MODELS)
def test_predict_uses_z_zero_and_never_sees_actions(name: str) -> None:
    cfg = tiny(name, dropout=0.2)
    torch.manual_seed(2)
    model = build_model(cfg)
    batch = random_batch(cfg)
    first, f1 = model.predict(batch["state"], batch["force"])
    torch.manual_seed(99)  # different global RNG: no dropout, no sampling at inference
    second, f2 = model.predict(batch["state"], batch["force"])
    assert torch.equal(first, second)
    model.eval()
    with torch.no_grad():
        z0 = torch.zeros(4, cfg.latent)
        direct, _ = model.decode(batch["state"], batch["force"], None, z0)
        # the CVAE's mean for these actions is not zero, so z = mu gives another chunk
        _, mu, _ = model.encode_latent(batch["state"], batch["actions"], batch["is_pad"])
        with_mu, _ = model.decode(batch["state"], batch["force"], None, mu)
    assert torch.equal(direct, first)
    assert not torch.allclose(with_mu, first)


def test_force_loss_applies_the_temporal_weights() -> None:
    w50 = force_time_weights(50)
    assert w50[:20].tolist() == pytest.approx([1.4] * 20) and w50[20:].tolist() == pytest.approx([0.9] * 30)
    assert force_time_weights(10).tolist() == pytest.approx([1.4] * 4 + [0.9] * 6)

    cfg = tiny("afc")
    torch.manual_seed(3)
    model = build_model(cfg).eval()
    batch = random_batch(cfg, b=2)
    batch["future_pad"][1, 8:] = True
    out = model(batch)
    with torch.no_grad():
        z, mu, logvar = model.encode_latent(batch["state"], batch["actions"], batch["is_pad"])
        actions, memory = model.decode(batch["state"], batch["force"], None, z)
        pred = model._future_force(memory).numpy().astype(np.float64)
        # the study's target: the future frames' force features (the force encoder's projection)
        target = model.force_encoder.proj(batch["future_force"]).numpy().astype(np.float64)
    assert pred.shape == target.shape == (2, 10, cfg.force_proj)
    total, count = 0.0, 0
    for b in range(2):
        for t in range(10):
            if batch["future_pad"][b, t]:
                continue
            weight = 1.4 if t < 4 else 0.9
            for c in range(pred.shape[-1]):
                x = abs(pred[b, t, c] - target[b, t, c])
                total += weight * (0.5 * x * x if x < 1.0 else x - 0.5)
                count += 1
    assert out["force"].item() == pytest.approx(total / count, rel=1e-5)
    assert out["loss"].item() == pytest.approx(
        out["l1"].item() + 10.0 * out["kl"].item() + 0.3 * out["force"].item(), rel=1e-5
    )
    # the same errors on far frames weigh 0.9/1.4 of near ones
    p = torch.zeros(1, 10, 6)
    near = torch.zeros(1, 10, 6)
    near[0, 0] = 0.5
    far = torch.zeros(1, 10, 6)
    far[0, 9] = 0.5
    pad = torch.zeros(1, 10, dtype=torch.bool)
    w = force_time_weights(10)
    ratio = weighted_smooth_l1(p, far, pad, w) / weighted_smooth_l1(p, near, pad, w)
    assert ratio.item() == pytest.approx(0.9 / 1.4)


def test_force_target_raw_and_features_back_to_force() -> None:
    raw = PolicyConfig(model="afc", width=16, heads=2, ff=32, chunk=10, force_window=10, force_horizon=10,
                       force_proj=16, force_out=16, force_target="force")  # fmt: skip
    model = build_model(raw).eval()
    batch = random_batch(raw, b=2)
    with torch.no_grad():
        assert torch.equal(model._force_target(batch["future_force"]), batch["future_force"])
    feat = build_model(dataclasses.replace(raw, force_target="features")).eval()
    x = torch.rand(3, 10, 6)
    with torch.no_grad():
        back = feat._features_to_force(feat.force_encoder.proj(x))
    assert torch.allclose(back, x, atol=1e-4)  # predicted features read back as a force (viewer)
    _, future = feat.predict(batch["state"], batch["force"])
    assert future.shape == (2, 10, 6)
    with pytest.raises(ValueError, match="force_target"):
        PolicyConfig(model="afc", force_target="wrench")


def toy(cfg: PolicyConfig, n: int, seed: int) -> dict:
    """Future positions = position now + the latest force integrated over the chunk: the state
    explains part of the chunk, only the force explains the rest."""
    g = torch.Generator().manual_seed(seed)
    state = torch.rand(n, cfg.state_dim, generator=g)
    force = torch.rand(n, cfg.force_window, cfg.force_dim, generator=g) * 0.2
    push = torch.rand(n, 1, 3, generator=g)  # the force the person holds over the last frames
    force[:, -3:, :3] = push
    steps = torch.arange(1, cfg.chunk + 1, dtype=torch.float32).view(1, -1, 1)
    actions = 0.2 + 0.5 * state[:, None, :3] + 0.04 * steps * (push - 0.5)
    future = force[:, -1:].expand(-1, cfg.force_horizon, -1).clone()
    return {
        "state": state,
        "force": force,
        "actions": actions,
        "is_pad": torch.zeros(n, cfg.chunk, dtype=torch.bool),
        "future_force": future,
        "future_pad": torch.zeros(n, cfg.force_horizon, dtype=torch.bool),
    }


def train(cfg: PolicyConfig, data: dict, steps: int, seed: int) -> tuple[torch.nn.Module, list[float]]:
    with deterministic(seed, threads=1):
        model = build_model(cfg)
        opt = make_optimizer(model, cfg)
        rng = np.random.default_rng(seed)
        n = data["state"].shape[0]
        losses = []
        for _ in range(steps):
            idx = torch.from_numpy(rng.integers(0, n, cfg.batch))
            out = model({k: v[idx] for k, v in data.items()})
            opt.zero_grad()
            out["loss"].backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.clip)
            opt.step()
            losses.append(out["l1"].item())
    return model, losses


def test_training_learns_the_toy_task_and_force_models_use_the_force() -> None:
    cfgs = {name: tiny(name, kl_weight=1.0) for name in MODELS}
    data = toy(cfgs["act"], 512, seed=10)
    held = toy(cfgs["act"], 256, seed=11)
    constant = data["actions"].mean(0, keepdim=True)
    const_err = (held["actions"] - constant).abs().mean().item()
    err = {}
    for name, cfg in cfgs.items():
        model, losses = train(cfg, data, steps=200, seed=0)
        assert np.mean(losses[-20:]) < 0.5 * np.mean(losses[:20]), name
        pred, _ = model.predict(held["state"], held["force"])
        err[name] = (pred - held["actions"]).abs().mean().item()
        assert err[name] < 0.7 * const_err, (name, err[name], const_err)
    # only the force explains the push; ACT cannot see it
    assert err["act_force"] < 0.8 * err["act"], err
    assert err["afc"] < 0.8 * err["act"], err


@pytest.mark.parametrize("name", ["act_force", "afc"])
def test_same_seed_gives_bitwise_identical_parameters(name: str) -> None:
    cfg = tiny(name, dropout=0.1)
    data = toy(cfg, 64, seed=4)
    a, _ = train(cfg, data, steps=15, seed=7)
    b, _ = train(cfg, data, steps=15, seed=7)
    c, _ = train(cfg, data, steps=15, seed=8)
    sa, sb, sc = a.state_dict(), b.state_dict(), c.state_dict()
    assert all(sa[k].numpy().tobytes() == sb[k].numpy().tobytes() for k in sa)
    assert any(sa[k].numpy().tobytes() != sc[k].numpy().tobytes() for k in sa)


@pytest.mark.parametrize("name", MODELS)
def test_force_dependence(name: str) -> None:
    cfg = tiny(name)
    torch.manual_seed(6)
    model = build_model(cfg)
    batch = random_batch(cfg)
    a1, _ = model.predict(batch["state"], batch["force"])
    a2, _ = model.predict(batch["state"], batch["force"].flip(1) * 0.5)
    if name == "act":
        assert torch.equal(a1, a2)
        a3, _ = model.predict(batch["state"], None)  # ACT runs without any force at all
        assert torch.equal(a1, a3)
        torch.manual_seed(0)
        with_force = model(batch)["loss"]
        torch.manual_seed(0)
        without = model({k: v for k, v in batch.items() if k != "force"})["loss"]
        assert torch.equal(with_force, without)
    else:
        assert not torch.allclose(a1, a2)
        with pytest.raises(ValueError, match="force"):
            model.predict(batch["state"], None)


def test_param_groups_give_the_backbone_its_own_rate() -> None:
    cfg = tiny("afc", image_encoder="small-cnn", image_shape=(24, 24), lr=1e-4, lr_backbone=1e-5)
    model = build_model(cfg)
    groups = param_groups(model, cfg)
    assert [g["lr"] for g in groups] == [1e-4, 1e-5]
    assert all(g["weight_decay"] == 1e-4 for g in groups)
    backbone = {id(p) for p in model.image_encoder.backbone.parameters()}
    assert {id(p) for p in groups[1]["params"]} == backbone
    n = sum(len(g["params"]) for g in groups)
    assert n == len(list(model.parameters()))
    assert len(param_groups(build_model(tiny("afc")), cfg)) == 1  # no images, one group


def test_config_round_trip_and_errors() -> None:
    cfg = tiny("act_force", image_encoder="small-cnn", image_shape=(24, 24))
    d = cfg.to_json()
    assert d["image_shape"] == [24, 24]
    assert PolicyConfig.from_json(d) == cfg
    assert PolicyConfig(model="act-force").model == "act_force"
    with pytest.raises(ValueError, match="bogus"):
        PolicyConfig.from_json(d | {"bogus": 1})
    with pytest.raises(ValueError, match="unknown policy model"):
        PolicyConfig(model="diffusion")
    with pytest.raises(ValueError, match="divisible"):
        PolicyConfig(model="act", width=30, heads=4)
    with pytest.raises(ValueError, match="noise"):
        dataclasses.replace(cfg, noise=0.05)
    with pytest.raises(ValueError, match="unknown image encoder"):
        build_model(dataclasses.replace(cfg, image_encoder="resnet-from-the-internet"))
