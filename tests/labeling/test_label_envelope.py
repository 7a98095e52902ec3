"""Min/max envelopes: exact bucket edges, peaks kept, full resolution for short windows, gaps."""

from __future__ import annotations

import numpy as np
import pytest

from replay.labeling.envelope import bucket_edges, envelope


def _brute(t, v, t0, t1, n):
    """The envelope by a plain loop over buckets (the reference)."""
    edges = [t0 + (t1 - t0) * i // n for i in range(n + 1)]
    lo, hi = [], []
    for a, b in zip(edges, edges[1:], strict=False):
        m = (t >= a) & (t < b)
        lo.append(np.nanmin(v[m], axis=0) if m.any() else np.full(v.shape[1], np.nan))
        hi.append(np.nanmax(v[m], axis=0) if m.any() else np.full(v.shape[1], np.nan))
    return np.array(edges[:-1]), np.array(lo), np.array(hi)


def test_edges_are_exact_integers_even_for_huge_spans():
    e = bucket_edges(10, 17, 3)
    assert e.tolist() == [10, 12, 14, 17]
    big = bucket_edges(0, 9 * 10**18, 100_000)  # span * i would overflow int64
    assert big[-1] == 9 * 10**18 and big[50_000] == 45 * 10**17


def test_buckets_equal_a_brute_force_loop_on_irregular_stamps():
    rng = np.random.default_rng(3)
    t = np.sort(rng.integers(0, 1_000_000, size=5000)).astype(np.int64)
    v = rng.normal(size=(5000, 3))
    env = envelope(t, v, 100_000, 900_000, 97)
    edges, lo, hi = _brute(t, v, 100_000, 900_000, 97)
    assert not env.full and env.count == int(((t >= 100_000) & (t < 900_000)).sum())
    np.testing.assert_array_equal(env.t_ns, edges)
    np.testing.assert_array_equal(env.lo, lo)
    np.testing.assert_array_equal(env.hi, hi)


def test_picked_columns_equal_the_columns_of_the_whole_envelope():
    rng = np.random.default_rng(4)
    t = np.arange(3000, dtype=np.int64) * 7
    v = rng.normal(size=(3000, 6))
    whole = envelope(t, v, 0, 21_000, 50)
    picked = envelope(t, v, 0, 21_000, 50, columns=[4, 1])
    np.testing.assert_array_equal(picked.hi, whole.hi[:, [4, 1]])
    np.testing.assert_array_equal(picked.lo, whole.lo[:, [4, 1]])
    full = envelope(t, v, 0, 70, 50, columns=[5])  # 10 samples: full resolution, one column
    assert full.full and full.lo.shape == (10, 1) and (full.lo[:, 0] == v[:10, 5]).all()


def test_a_single_spike_survives_decimation():
    t = np.arange(600_000, dtype=np.int64) * 1_000_000  # 10 min at 1 kHz
    v = np.zeros((600_000, 1))
    v[123_457, 0] = 50.0
    env = envelope(t, v, 0, int(t[-1]) + 1, 1000)
    assert env.hi.max() == 50.0 and np.count_nonzero(env.hi) == 1
    assert len(env.t_ns) == 1000 and env.bucket_ns == (int(t[-1]) + 1) // 1000


def test_fewer_samples_than_buckets_give_the_samples_themselves():
    t = np.arange(0, 100, 10, dtype=np.int64)
    v = np.arange(10.0).reshape(-1, 1)
    env = envelope(t, v, 15, 65, 1000)
    assert env.full and env.count == 5
    assert env.t_ns.tolist() == [20, 30, 40, 50, 60]
    assert env.lo[:, 0].tolist() == [2, 3, 4, 5, 6] and env.hi is env.lo
    # t1 is exclusive
    assert envelope(t, v, 20, 60, 1000).t_ns.tolist() == [20, 30, 40, 50]


def test_empty_buckets_and_nan_samples():
    t = np.array([0, 1, 2, 90, 91], dtype=np.int64)
    v = np.array([[1.0], [np.nan], [3.0], [np.nan], [np.nan]])
    env = envelope(t, v, 0, 100, 4)  # 5 samples, 4 buckets of 25 ns
    assert env.lo[:, 0].tolist()[0] == 1.0 and env.hi[0, 0] == 3.0  # NaN skipped
    assert np.isnan(env.lo[1:, 0]).all()  # empty buckets, and one of NaN only


@pytest.mark.parametrize("t0,t1,n", [(5, 5, 10), (6, 5, 10), (0, 10, 0), (0, 10, 10**6)])
def test_bad_windows_are_refused(t0, t1, n):
    with pytest.raises(ValueError):
        envelope(np.arange(10, dtype=np.int64), np.zeros(10), t0, t1, n)
