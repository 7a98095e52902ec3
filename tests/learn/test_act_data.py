"""Frames, filtering, normalisation and batches of the action-chunking policies (issue #8)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("torch")

from replay.learn.act import PolicyConfig  # noqa: E402
from replay.learn.act.data import (  # noqa: E402
    CausalFilter,
    Normaliser,
    PolicyDataset,
    filter_zero_phase,
    frames_from_log,
    relative_steps,
)
from replay.learn.act.train import build_dataset  # noqa: E402
from replay.log import Log, Stream  # noqa: E402
from tests.act_logs import make_log, make_logs  # noqa: E402

TINY = dict(chunk=10, execute=2, force_window=10, force_horizon=10, noise=0.02)


def cfg(model: str = "afc", **kw) -> PolicyConfig:
    return PolicyConfig(model, **{**TINY, **kw})


def _phase_deg(y: np.ndarray, t: np.ndarray, hz: float) -> float:
    """Phase of ``y`` against sin(2π hz t) by least squares (positive = lag)."""
    a = np.column_stack([np.sin(2 * np.pi * hz * t), np.cos(2 * np.pi * hz * t)])
    s, c = np.linalg.lstsq(a, y, rcond=None)[0]
    return float(-np.degrees(np.arctan2(c, s)))


def test_zero_phase_has_no_lag_and_causal_lags_on_a_sinusoid():
    t = np.arange(0, 4.0, 1e-3)
    x = np.sin(2 * np.pi * 2.0 * t)[:, None]
    mid = slice(500, -500)  # away from the ends, where the padding acts
    zp = filter_zero_phase(x, 1000.0)[:, 0]
    assert abs(_phase_deg(zp[mid], t[mid], 2.0)) < 0.5
    # the causal filter at the 50 Hz tick: 2nd-order Butterworth, 10 Hz, lags ~ 16° at 2 Hz
    tk = t[::20]
    causal = CausalFilter(50.0).block(x[::20])[:, 0]
    lag = _phase_deg(causal[25:], tk[25:], 2.0)
    assert 10.0 < lag < 25.0


def test_zero_phase_step_is_centred_and_causal_step_is_late():
    t = np.arange(0, 2.0, 1e-3)
    x = (t >= 1.0).astype(float)[:, None]
    zp = filter_zero_phase(x, 1000.0)[:, 0]
    assert zp[1000] == pytest.approx(0.5, abs=0.05)  # symmetric about the step: no delay
    causal = CausalFilter(1000.0).block(x)[:, 0]
    half = t[np.argmax(causal >= 0.5)] - 1.0
    assert 0.01 < half < 0.05  # the causal filter crosses half-way tens of ms late


def test_causal_filter_step_by_step_equals_block_and_starts_steady():
    rng = np.random.default_rng(3)
    x = rng.normal(5.0, 1.0, size=(80, 6))
    one = CausalFilter(50.0)
    rows = np.array([one(r) for r in x])
    np.testing.assert_array_equal(rows, CausalFilter(50.0).block(x))
    const = CausalFilter(50.0).block(np.full((20, 6), 3.0))
    np.testing.assert_allclose(const, 3.0, atol=1e-12)  # no start-up transient from zero


def test_frames_at_50hz_zero_order_hold_and_both_filters():
    log = make_log(0, duration_s=2.0)
    c = cfg()
    zp, ca = frames_from_log(log, c, zero_phase=True), frames_from_log(log, c, zero_phase=False)
    assert len(zp["t_ns"]) == 101 and np.all(np.diff(zp["t_ns"]) == 20_000_000)
    s = log["robot/state"]
    k = 7  # 140 ms: the 100 Hz sample at 140 ms exactly
    np.testing.assert_array_equal(zp["state"][k, :9], s.values[14])
    np.testing.assert_allclose(
        zp["state"][k, 9:], (s.values[14, :3] - s.values[12, :3]) * 50.0
    )  # velocity over a frame
    np.testing.assert_array_equal(zp["position"], zp["state"][:, :3])
    assert zp["state"].shape[1] == 12 and np.all(zp["state"][0, 9:] == 0.0)
    assert zp["force"].shape == (101, 6)
    assert not np.allclose(zp["force"], ca["force"])
    # the zero-phase force tracks the noise-free force better than the raw sample does
    raw = log["robot/wrench"].values[::20]
    assert np.std(np.diff(zp["force"][:, 0])) < np.std(np.diff(raw[:, 0]))


@pytest.mark.parametrize("missing", ["robot/wrench", "robot/state"])
def test_missing_stream_is_named_with_the_file(missing, tmp_path):
    from replay.readers.writers import write_log

    log = make_log(0, duration_s=0.5)
    kept = {k: v for k, v in log.streams.items() if k != missing}
    path = tmp_path / "bad.mcap"
    write_log(Log(kept, log.events, metadata=log.metadata), path)
    with pytest.raises(ValueError, match=rf"bad\.mcap.*{missing}"):
        build_dataset([path], cfg())


def test_malformed_state_is_refused():
    log = make_log(0, duration_s=0.5)
    s = log["robot/state"]
    short = Stream("robot/state", s.t_ns, s.values[:, :3], ("x", "y", "z"))
    bad = log.replace(streams={**log.streams, "robot/state": short})
    with pytest.raises(ValueError, match="9 of x y z r11"):
        frames_from_log(bad, cfg())


def test_normaliser_round_trip_and_constant_channel():
    frames = [frames_from_log(g, cfg()) for g in make_logs(2, duration_s=1.0)]
    n = Normaliser.fit(frames, chunk=10)
    for kind, key in (("state", "state"), ("force", "force")):
        x = frames[0][key]
        y = n.apply(kind, x)
        assert np.all(np.isfinite(y))
        np.testing.assert_allclose(n.invert(kind, y), x, atol=1e-12)
    # actions: relative positions, one range per chunk step and channel
    p = frames[0]["position"]
    chunks = np.stack([p[np.minimum(np.arange(k + 1, k + 11), len(p) - 1)] - p[k] for k in range(len(p) - 1)])
    assert n.lo["action"].shape == (10, 3)
    y = n.apply("action", chunks)
    np.testing.assert_allclose(n.invert("action", y), chunks, atol=1e-12)
    assert y[..., :2].min() >= -1e-12 and y[..., :2].max() <= 1 + 1e-12
    # over both logs each step's range is exactly [0, 1], and a step further ahead spans more
    lo, hi = zip(*(relative_steps(f["position"], 10) for f in frames), strict=True)
    np.testing.assert_array_equal(n.lo["action"], np.min(lo, axis=0))
    np.testing.assert_array_equal(n.hi["action"], np.max(hi, axis=0))
    span = n.hi["action"][:, 0] - n.lo["action"][:, 0]
    assert span[-1] > 3 * span[0] > 0
    z = n.apply("state", frames[0]["state"])[:, 2]  # z never changes: span 1, maps to 0
    np.testing.assert_array_equal(z, 0.0)
    back = Normaliser.from_json(n.to_json())
    for kind in ("state", "force", "action"):
        np.testing.assert_array_equal(back.lo[kind], n.lo[kind])
        np.testing.assert_array_equal(back.hi[kind], n.hi[kind])
    with pytest.raises(ValueError, match="normaliser"):
        Normaliser.from_json({"state": {}})


def _dataset(**kw) -> PolicyDataset:
    return build_dataset(make_logs(2, duration_s=1.0), cfg(**kw))


def test_batch_contract_shapes_and_padding():
    ds = _dataset()
    frames = frames_from_log(make_log(0, trial=1, duration_s=1.0), ds.cfg)
    n = len(frames["state"])  # 51 frames per log; 50 samples each (the last has no future)
    assert len(ds) == 2 * (n - 1)
    b = ds.samples(np.array([0, n - 2, n - 1]))  # log 1 frame 0, log 1 frame n-2, log 2 frame 0
    assert b["state"].shape == (3, 12) and b["force"].shape == (3, 10, 6)
    assert b["actions"].shape == (3, 10, 3) and b["is_pad"].shape == (3, 10)
    assert b["future_force"].shape == (3, 10, 6) and b["future_pad"].shape == (3, 10)
    assert all(v.dtype.is_floating_point for k, v in b.items() if "pad" not in k)
    f = b["force"].numpy()
    np.testing.assert_array_equal(f[0], np.repeat(f[0, -1:], 10, axis=0))  # first frame repeated
    np.testing.assert_array_equal(f[2], np.repeat(f[2, -1:], 10, axis=0))  # log 2 pads with its own
    assert not np.array_equal(f[2, -1], f[1, -1])
    norm = ds.normaliser
    # actions are relative: the next positions minus the current one
    want = norm.apply("action", frames["position"][1:11] - frames["position"][0]).astype(np.float32)
    np.testing.assert_allclose(b["actions"][0].numpy(), want, rtol=1e-6)
    # frame n-2 of log 1 has exactly one future frame: the rest is padding, repeating it
    assert b["is_pad"][1].tolist() == [False] + [True] * 9
    assert b["future_pad"][1].tolist() == [False] + [True] * 9
    raw = norm.invert("action", b["actions"][1].numpy().astype(np.float64))  # per-step ranges
    np.testing.assert_allclose(raw, np.repeat(raw[:1], 10, axis=0), atol=1e-6)
    assert not b["is_pad"][0].any() and not b["is_pad"][2].any()


def test_noise_only_in_training_batches_and_bounded():
    ds = _dataset()
    rows = np.arange(len(ds))
    clean = ds.samples(rows)
    noisy = ds.samples(rows, np.random.default_rng(1))
    for key in ("state", "force"):
        d = (noisy[key] - clean[key]).numpy()
        assert np.abs(d).max() <= 0.02 + 1e-6
        assert np.abs(d).max() > 0.015  # it is there, and uniform up to the bound
    for key in ("actions", "future_force", "is_pad"):
        assert np.array_equal(noisy[key].numpy(), clean[key].numpy())  # targets are never noisy
    # batch(train=False): the same rows as train=True would draw, without noise
    rng_a, rng_b = np.random.default_rng(5), np.random.default_rng(5)
    evalb = ds.batch(rng_a, 8, train=False)
    rows8 = np.random.default_rng(5).integers(0, len(ds), size=8)
    np.testing.assert_array_equal(evalb["state"].numpy(), ds.samples(rows8)["state"].numpy())
    trainb = ds.batch(rng_b, 8, train=True)
    assert not np.array_equal(trainb["state"].numpy(), evalb["state"].numpy())


def test_images_follow_the_camera_when_configured():
    logs = [make_log(0, trial=t, duration_s=1.0, images=True) for t in (1, 2)]
    c = cfg("act", image_encoder="small-cnn", image_shape=(24, 24))
    ds = build_dataset(logs, c)
    b = ds.batch(np.random.default_rng(0), 4)
    assert b["images"].shape == (4, 24, 24)
    assert 0.0 <= float(b["images"].min()) and float(b["images"].max()) <= 1.0
    with pytest.raises(ValueError, match="camera/top.*images"):
        build_dataset(make_logs(1, duration_s=1.0), c)
