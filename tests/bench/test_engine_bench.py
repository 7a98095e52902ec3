"""The engine benchmark's controllers do what they say, and the step path's rewrite kept its outputs."""

from __future__ import annotations

import numpy as np

from replay.bench import _wrench_log
from replay.bench.controllers import null_pipeline, proportional_pipeline
from replay.engine import run_open_loop


def test_the_proportional_controller_follows_the_force_within_its_speed_cap():
    log = _wrench_log(seconds=2.0)
    run = run_open_loop(
        log, proportional_pipeline(gain=0.01, max_speed=0.08), rate_hz=1000.0, vectorised=False
    )
    twist = run.outputs["command/twist"].values
    force = log["human/wrench"].values[: len(twist), :2]
    expected = 0.01 * force
    speed = np.hypot(expected[:, 0], expected[:, 1])
    over = speed > 0.08
    expected[over] *= (0.08 / speed[over])[:, None]
    assert over.any() and (~over).any()  # both branches are exercised
    np.testing.assert_allclose(twist[:, :2], expected, rtol=1e-12, atol=1e-15)
    assert (twist[:, 2:] == 0).all()


def test_the_null_pipeline_commands_nothing_at_every_tick():
    log = _wrench_log(seconds=1.0)
    run = run_open_loop(log, null_pipeline(), rate_hz=1000.0, vectorised=False)
    assert len(run.outputs["command/twist"]) == 1000
    assert (run.outputs["command/twist"].values == 0).all()
    assert np.isnan(run.outputs["command/target"].values).all()


def test_streams_that_start_late_are_absent_until_their_first_sample():
    """The step path builds observations from lists; before every stream has started it checks
    each stream's stamp, after it does not: both halves against the vectorised block."""
    from replay.log import WRENCH_COLUMNS, Log, Stream
    from replay.pipelines.base import Command, Intent, Pipeline

    seen_at: list[tuple[int, tuple[str, ...], dict]] = []

    class Spy:
        def reset(self, ctx):
            pass

        def update(self, t_ns, obs):
            seen_at.append((t_ns, tuple(obs.values), dict(obs.stamp_ns)))
            return Intent()

        def command(self, t_ns, obs, intent):
            return Command()

    t_a = np.arange(0, 100_000_000, 10_000_000, dtype=np.int64)  # 10 samples from 0
    t_b = np.arange(45_000_000, 100_000_000, 10_000_000, dtype=np.int64)  # from 45 ms
    log = Log.from_streams(
        [
            Stream("a/wrench", t_a, np.ones((len(t_a), 6)), WRENCH_COLUMNS),
            Stream("b/wrench", t_b, np.ones((len(t_b), 6)), WRENCH_COLUMNS),
        ]
    )
    spy = Spy()
    run_open_loop(log, Pipeline("spy", spy, spy, ("b/wrench", "a/wrench")), rate_hz=100.0, vectorised=False)
    names = {t: n for t, n, _ in seen_at}
    assert names[40_000_000] == ("a/wrench",) and names[50_000_000] == ("a/wrench", "b/wrench")
    stamps = {t: s for t, _, s in seen_at}
    assert stamps[50_000_000] == {"a/wrench": 50_000_000, "b/wrench": 45_000_000}


def test_the_decompression_limit_decompresses_every_chunk(tmp_path):
    """The reader's limit reads each chunk from the summary's index: all of their bytes, exactly."""
    from mcap.reader import make_reader

    from replay.bench import _decompress_only
    from replay.readers.writers import write_mcap
    from replay.testing.synthetic import comanipulation_like

    path = tmp_path / "bench.mcap"
    write_mcap(comanipulation_like(5.0), path)
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert len(summary.chunk_indexes) >= 1
    assert _decompress_only(path) == sum(c.uncompressed_size for c in summary.chunk_indexes)
