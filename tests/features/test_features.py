"""Haptic features: known answers, the near-zero rules, causal filtering, labelled tables."""

from __future__ import annotations

import numpy as np
import pytest

from replay.features import (
    FEATURE_NAMES,
    FORCE_FEATURE_NAMES,
    HapticFeatureExtractor,
    feature_groups,
    feature_table,
    haptic_features,
)
from replay.log import WRENCH_COLUMNS, Log, Segment, Stream
from replay.testing.synthetic import comanipulation_like

XY = [
    FEATURE_NAMES.index(f"force_xy_{m}")
    for m in ("efficiency_h", "efficiency_r", "team", "negotiation", "similarity")
]


def wrench(fx=0.0, fy=0.0, fz=0.0, tx=0.0, ty=0.0, tz=0.0) -> np.ndarray:
    return np.array([[fx, fy, fz, tx, ty, tz]])


@pytest.mark.parametrize(
    "h, r, expected",
    [
        ((3, 0), (2, 0), [1, 1, 1, 1, 2 / 3]),  # both push the same way
        ((3, 0), (-3, 0), [0, 0, 0, 0, 1]),  # they only squeeze the box
        ((3, 0), (0, 4), [9 / 15, 16 / 20, 5 / 7, 0.5, 0.75]),  # perpendicular: net (3, 4)
        ((0, 0), (0, 0), [0, 0, 1, 1, 1]),  # nobody pushes
        ((0, 2), (0, 0.1), [1, 0, 1, 0.5, 0.05]),  # the robot is below the 0.5 N floor
        ((4, 0), (-1, 0), [1, 0, 0.6, 0, 0.25]),  # the human wins: net (3, 0)
    ],
)
def test_force_features_in_the_xy_plane(h, r, expected):
    out = haptic_features(wrench(*h), wrench(*r))[0]
    np.testing.assert_allclose(out[XY], expected, atol=1e-12)


def test_planes_and_kinds_take_their_own_columns():
    # only vertical forces and a yaw torque: xy force features see nothing, xz/yz see them
    out = dict(zip(FEATURE_NAMES, haptic_features(wrench(fz=5, tz=1), wrench(fz=5, tz=-1))[0], strict=True))
    assert out["force_xy_team"] == 1.0 and out["force_xy_negotiation"] == 1.0  # nobody pushes in xy
    assert out["force_xz_negotiation"] == 1.0 and out["force_yz_team"] == 1.0  # aligned along z
    assert out["torque_xz_negotiation"] == 0.0 and out["torque_yz_team"] == 0.0  # opposed yaw torques
    assert out["torque_xy_negotiation"] == 1.0  # no roll or pitch torque


def test_every_feature_stays_in_the_unit_interval():
    rng = np.random.default_rng(3)
    out = haptic_features(rng.normal(0, 10, (5000, 6)), rng.normal(0, 10, (5000, 6)))
    assert out.shape == (5000, 30) and np.isfinite(out).all()
    assert out.min() >= 0.0 and out.max() <= 1.0


def test_names_and_groups():
    assert len(FEATURE_NAMES) == 30 == len(set(FEATURE_NAMES))
    assert FORCE_FEATURE_NAMES == tuple(n for n in FEATURE_NAMES if not n.startswith("torque"))
    g = feature_groups()
    assert [len(g[f"plane:{p}"]) for p in ("xy", "xz", "yz")] == [10, 10, 10]
    assert len(g["kind:force"]) == len(g["kind:torque"]) == 15
    assert (len(g["role:individual"]), len(g["role:dyadic"])) == (12, 18)


def test_shapes_are_checked():
    with pytest.raises(ValueError, match=r"\(T, 6\)"):
        haptic_features(np.zeros((4, 3)), np.zeros((4, 3)))


def noisy(seed: int, n: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    fh, fr = rng.normal(0, 5, (n, 6)), rng.normal(0, 5, (n, 6))
    fh[:4] = np.nan  # the human stream has not started yet
    fh[200:260, :3] = 0.01  # below the floor for a while
    fr[300:400] = 0.0
    return fh, fr


def test_step_path_gives_the_same_bits_as_the_block_path():
    fh, fr = noisy(1, 3000)
    ext = HapticFeatureExtractor()
    block = ext.transform(fh, fr)
    ext.reset()
    steps = np.array([ext.update(a, b) for a, b in zip(fh, fr, strict=True)])
    ext.reset()
    mixed = np.concatenate(
        [
            ext.transform(fh[:700], fr[:700]),
            np.array([ext.update(a, b) for a, b in zip(fh[700:900], fr[700:900], strict=True)]),
            ext.transform(fh[900:], fr[900:]),
        ]
    )
    assert np.isnan(block[:4]).all() and np.isfinite(block[4:]).all()
    assert np.array_equal(block, steps, equal_nan=True)
    assert np.array_equal(block, mixed, equal_nan=True)


def test_the_filter_is_causal_low_pass_and_starts_settled():
    n, rate = 1000, 125.0
    t = np.arange(n) / rate
    ext = HapticFeatureExtractor(rate_hz=rate, cutoff_hz=5.0)
    const = np.tile([3.0, 0, 0, 0, 0, 0], (n, 1))
    ext._filter(np.concatenate([const, const], axis=1))  # noqa: SLF001 - the filter alone
    ext.reset()
    settled = ext._filter(np.concatenate([const, -const], axis=1))  # noqa: SLF001
    np.testing.assert_allclose(settled[:, 0], 3.0, atol=1e-12)  # no start-up transient
    fast = np.zeros((n, 12))
    fast[:, 0] = np.sin(2 * np.pi * 40 * t)  # 40 Hz, far above the 5 Hz cutoff
    ext.reset()
    assert np.abs(ext._filter(fast)[200:, 0]).max() < 0.05  # noqa: SLF001
    step = np.zeros((n, 12))
    step[500:, 0] = 1.0
    ext.reset()
    y = ext._filter(step)  # noqa: SLF001
    assert np.all(y[:500, 0] == 0.0)  # nothing before the step (causal)
    assert 0.9 < y[600, 0] < 1.1


def test_bad_cutoff_is_refused():
    with pytest.raises(ValueError, match="half the rate"):
        HapticFeatureExtractor(rate_hz=125, cutoff_hz=80)


def two_phase_log() -> Log:
    """2 s of harmony then 2 s of opposed pushing, at 1 kHz, labelled WH then CP."""
    t = np.arange(4000, dtype=np.int64) * 1_000_000
    fh = np.zeros((4000, 6))
    fr = np.zeros((4000, 6))
    fh[:, 0] = 10.0
    fr[:2000, 0], fr[2000:, 0] = 5.0, -8.0
    streams = [
        Stream("human/wrench", t, fh, WRENCH_COLUMNS),
        Stream("robot/wrench", t, fr, WRENCH_COLUMNS),
    ]
    segs = [
        Segment(0, 2_000_000_000, "WH", "ground-truth"),
        Segment(2_000_000_000, 4_000_000_000, "CP", "ground-truth"),
    ]
    return Log.from_streams(
        streams, [], segs, {"log_id": "two", "participant": 3, "trial": 2, "condition": "x"}
    )


def test_feature_tables_per_tick_window_and_segment():
    log = two_phase_log()
    ticks = feature_table(log, per="tick")
    assert list(ticks.columns[:7]) == [
        "log_id",
        "participant",
        "trial",
        "condition",
        "start_ns",
        "end_ns",
        "label",
    ]
    assert (ticks.participant == "3").all() and len(ticks) == 500  # 4 s at 125 Hz, the last tick at 3.992 s
    assert (ticks.end_ns - ticks.start_ns == 8_000_000).all()
    wh = ticks[ticks.label == "WH"]
    assert len(wh) == 250 and (wh.force_xy_negotiation == 1.0).all()
    late_cp = ticks[(ticks.label == "CP") & (ticks.start_ns > 2_500_000_000)]
    np.testing.assert_allclose(late_cp.force_xy_negotiation, 0.0, atol=1e-9)  # filter settled: opposed

    win = feature_table(log, per="window", window_s=0.16)  # 20 ticks a window
    # window 12 holds ticks 240..259: ten WH, ten CP, and a tie goes to the first in PATTERNS
    assert len(win) == 25 and list(win.label[:13]) == ["WH"] * 13 and set(win.label[13:]) == {"CP"}
    np.testing.assert_allclose(win.force_xy_team[0], ticks.force_xy_team[:20].mean())

    seg = feature_table(log, per="segment")
    assert list(seg.label) == ["WH", "CP"] and seg.force_xy_similarity[0] == pytest.approx(0.5)


def test_tables_use_given_segments_and_name_a_log_without_wrenches():
    log = comanipulation_like(6.0, seed=2)
    table = feature_table(log, per="window", segments=[Segment(log.start_ns, log.end_ns, "CD", "novice")])
    assert set(table.label) == {"CD"}
    no_robot = log.replace(streams={k: v for k, v in log.streams.items() if k != "robot/wrench"})
    with pytest.raises(ValueError, match="synthetic: no robot/wrench stream"):
        feature_table(no_robot)


def test_features_command_writes_a_labelled_table_and_uses_a_label_store(tmp_path):
    import pandas as pd
    from typer.testing import CliRunner

    from replay.cli import app
    from replay.labeling import LabelDoc, LabelStore
    from replay.readers.writers import write_log

    log = two_phase_log()
    write_log(log, tmp_path / "two.mcap", "mcap")
    runner = CliRunner()
    res = runner.invoke(app, ["features", str(tmp_path / "two.mcap"), "--out", str(tmp_path / "t.parquet")])
    assert res.exit_code == 0, res.output
    table = pd.read_parquet(tmp_path / "t.parquet")
    assert len(table) == 25 and table.label.value_counts().to_dict() == {"WH": 13, "CP": 12}
    store = LabelStore(tmp_path / "labels")
    store.save(LabelDoc("two", "novice", (Segment(0, 4_000_000_000, "CD", "novice"),)))
    args = ["features", str(tmp_path / "two.mcap"), "--out", str(tmp_path / "s.csv"), "--per", "segment"]
    res = runner.invoke(app, [*args, "--labels", str(tmp_path / "labels"), "--annotator", "novice"])
    assert res.exit_code == 0, res.output
    assert list(pd.read_csv(tmp_path / "s.csv").label) == ["CD"]
    res = runner.invoke(app, [*args, "--labels", str(tmp_path / "labels"), "--annotator", "expert"])
    assert res.exit_code == 2 and "no labels of two by expert" in res.output
    assert not (tmp_path / "x.csv").exists()
