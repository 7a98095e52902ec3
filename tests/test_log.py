import numpy as np
import pytest

from replay.log import Event, Log, Segment, Stream, concat_streams


def make(name="s", n=5, c=2):
    return Stream(
        name, np.arange(n) * 10, np.arange(n * c, dtype=float).reshape(n, c), tuple("ab"[:c]), ("m",) * c
    )


def test_stream_is_immutable_and_typed():
    s = make()
    assert s.t_ns.dtype == np.int64 and s.values.dtype == np.float64
    with pytest.raises(ValueError):
        s.values[0, 0] = 1.0


def test_stream_shape_errors_name_the_stream():
    with pytest.raises(ValueError, match="stream 'x'"):
        Stream("x", np.arange(3), np.zeros((4, 1)), ("a",))
    with pytest.raises(ValueError, match="2 column names for 1 columns"):
        Stream("x", np.arange(3), np.zeros(3), ("a", "b"))


def test_equality_compares_values_bit_for_bit_and_nan_equal():
    a = Stream("s", [1, 2], [[np.nan], [1.0]], ("v",))
    b = Stream("s", [1, 2], [[np.nan], [1.0]], ("v",))
    c = Stream("s", [1, 2], [[np.nan], [1.0 + 1e-15]], ("v",))
    assert a == b and a != c


def test_between_and_rate():
    s = make(n=10)
    part = s.between(20, 50)
    assert part.t_ns.tolist() == [20, 30, 40]
    assert s.rate_hz() == pytest.approx(1e8)


def test_log_orders_streams_and_events_and_clips_segments():
    log = Log.from_streams(
        [make("b"), make("a")],
        events=[Event(30, "x"), Event(10, "y")],
        segments=[Segment(0, 35, "WH")],
        metadata={"trial": 1},
    )
    assert list(log.streams) == ["a", "b"]
    assert [e.t_ns for e in log.events] == [10, 30]
    cut = log.between(20, 40)
    assert cut.segments == (Segment(20, 35, "WH"),)
    assert [e.kind for e in cut.events] == ["x"]
    assert log.start_ns == 0 and log.end_ns == 40


def test_metadata_must_be_plain_data():
    with pytest.raises(TypeError):
        Log({}, metadata={"x": object()})


def test_concat_checks_pieces_agree():
    s = make()
    joined = concat_streams([s.between(0, 20), s.between(20, 100)])
    assert joined == s
    with pytest.raises(ValueError):
        concat_streams([s, make(c=1)])
