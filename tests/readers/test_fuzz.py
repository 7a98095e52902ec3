"""No input crashes a reader: a short seeded fuzz campaign, format checks by content and name,
and every input a longer campaign recorded (``tests/readers/fuzz_regressions/``) replayed.

The campaign is ``replay.testing.fuzz`` (``make fuzz`` runs a long one). An input passes when it
gives a ``Log`` or a one-line ``LogReadError`` naming the file, with none of its raw bytes.
"""

from __future__ import annotations

import json
import random
import re
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from replay.readers import LogReadError, detect_format, load_mapping, open_log
from replay.testing import fuzz, fuzz_campaign, fuzz_shards

#: inputs per reader in the CI campaign (10 readers: 5,000 inputs, about 1.5 min on 2 cores)
CI_INPUTS = 500
CI_SEED = 20261216
REGRESSIONS = Path(__file__).parent / "fuzz_regressions"


@pytest.fixture(scope="module")
def corpus(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("fuzz-corpus")
    fuzz.make_corpus(folder)
    return folder


# --------------------------------------------------------------------------- the harness itself


def test_mutations_are_deterministic_and_change_the_input():
    data = bytes(range(256)) * 8
    a = [fuzz.mutate(data, random.Random(f"1:x:{i}")) for i in range(50)]
    b = [fuzz.mutate(data, random.Random(f"1:x:{i}")) for i in range(50)]
    assert a == b
    assert sum(m != data for m in a) >= 45
    assert len({len(m) for m in a}) > 5  # truncations, insertions and deletions change the length


def test_classify_rules(tmp_path):
    t = fuzz.targets(tmp_path)["csv"]
    p = tmp_path / "x.csv"
    assert fuzz.classify(t, p, None)[0] == fuzz.OK
    assert fuzz.classify(t, p, LogReadError(p, "row 2", "not a number"))[0] == fuzz.HANDLED
    assert fuzz.classify(t, p, KeyError("x"))[0] == fuzz.UNHANDLED
    assert fuzz.classify(t, p, MemoryError())[0] == fuzz.UNHANDLED
    err = LogReadError(p, "", "x")
    err.args = (f"{p}: a\nb",)  # what a library's message made of it before errors.one_line
    assert fuzz.classify(t, p, err)[0] == fuzz.UNHANDLED
    assert fuzz.classify(t, p, LogReadError("/elsewhere/y.csv", "", "x"))[0] == fuzz.UNHANDLED


def _sleep(path: Path) -> None:
    time.sleep(120)


def _stall_once(path: Path) -> None:
    # the first read stalls (as a busy machine can stall a process), the second does not
    marker = path.with_suffix(".stalled")
    if not marker.exists():
        marker.write_text("")
        time.sleep(120)


def test_an_input_that_stalls_once_is_read_again_and_is_no_hang(tmp_path):
    empty = tmp_path / "empty.toml"
    empty.write_text("")
    fuzz._TARGETS["stall"] = fuzz.Target("stall", _stall_once, (LogReadError,))
    try:
        with fuzz.Worker(tmp_path / "corpus") as w:
            res = w.run("stall", empty, deadline=2, retry_deadline=30)
    finally:
        fuzz._TARGETS.clear()
    assert res["outcome"] == fuzz.OK and res["stalled_s"] == 2


def _allocate(path: Path) -> None:
    bytearray(fuzz.HEADROOM + (1 << 30))  # what a length field of 3 GiB would ask for


def test_a_hang_and_a_runaway_allocation_are_failures(tmp_path):
    empty = tmp_path / "empty.toml"
    empty.write_text("")
    # the worker is forked after this: it knows the two extra targets
    fuzz._TARGETS["sleep"] = fuzz.Target("sleep", _sleep, (LogReadError,))
    fuzz._TARGETS["allocate"] = fuzz.Target("allocate", _allocate, (LogReadError,))
    try:
        with fuzz.Worker(tmp_path / "corpus") as w:
            res = w.run("sleep", empty, deadline=3, retry_deadline=3)
            assert res["outcome"] == fuzz.UNHANDLED and "hang" in res["why"]
            assert res["stalled_s"] == 3  # read twice: it hung both times
            res = w.run("allocate", empty, deadline=30)
            assert res["outcome"] == fuzz.UNHANDLED and res["exception"].startswith("MemoryError")
            assert w.run("mapping", empty, deadline=30)["outcome"] == fuzz.OK  # a fresh worker
    finally:
        fuzz._TARGETS.clear()


# --------------------------------------------------------------------------- the CI campaign


@pytest.mark.parametrize("target", fuzz._NAMES)
def test_ci_campaign_has_no_unhandled_input(target, corpus, tmp_path):
    rep = fuzz.campaign(CI_INPUTS, CI_SEED, out=tmp_path / "found", names=[target], corpus=corpus)
    counts = rep.counts[target]
    assert sum(counts.values()) == CI_INPUTS
    assert counts[fuzz.OK] + counts[fuzz.HANDLED] > 0
    assert not rep.unhandled, json.dumps(rep.unhandled[:5], indent=1)


def test_parallel_parts_read_the_same_inputs(corpus, tmp_path):
    one = fuzz.campaign(60, 3, names=["mapping", "parquet"], corpus=corpus)
    two = fuzz.campaign(60, 3, names=["mapping", "parquet"], corpus=corpus, jobs=2)
    assert two.counts == one.counts
    assert two.ranges == one.ranges == {"mapping": [[0, 60]], "parquet": [[0, 60]]}


# --------------------------------------------------------------------------- a campaign in shards


def test_ranges_merge_and_leave_gaps():
    assert fuzz_shards.merge_ranges([[5, 9], [0, 3], [3, 4], [8, 12], [20, 20]]) == [[0, 4], [5, 12]]
    assert fuzz_shards.gaps([[0, 4], [5, 12]], 15) == [[4, 5], [12, 15]]
    assert fuzz_shards.gaps([], 3) == [[0, 3]]
    assert fuzz_shards.gaps([[0, 10]], 5) == []


def test_shards_add_up_fill_the_gaps_and_go_stale(tmp_path, capsys):
    shards = tmp_path / "shards"
    common = [
        "--shards",
        str(shards),
        "--targets",
        "mapping",
        "--seed",
        "4",
        "--out",
        str(tmp_path / "found"),
    ]
    assert fuzz_campaign.main([*common, "--inputs", "30", "--start", "10"]) == 0
    assert fuzz_campaign.main([*common, "--inputs", "50", "--fill", "--jobs", "2"]) == 0
    files = sorted(p.name for p in shards.glob("*.json"))
    # the first run read 10..40; the fill read what was left of 0..50
    assert files == [
        "mapping-seed4-0000000-0000010.json",
        "mapping-seed4-0000010-0000040.json",
        "mapping-seed4-0000040-0000050.json",
    ]
    assert fuzz_campaign.main([*common, "--summary", "--json", str(tmp_path / "sum.json")]) == 0
    doc = json.loads((tmp_path / "sum.json").read_text())
    r = doc["readers"]["mapping"]
    assert r["inputs"] == 50 and r["shards"] == 3 and r["stale_shards"] == 0
    assert r["ok"] + r["handled"] == 50 and not r["goal_met"] and not r["binary"]
    # a shard read by other code (another digest) no longer counts; one read twice is refused
    first = shards / files[0]
    stale = json.loads(first.read_text())
    stale["digest"] = "0" * 64
    first.write_text(json.dumps(stale))
    fuzz_campaign.main([*common, "--summary", "--json", str(tmp_path / "sum.json")])
    r = json.loads((tmp_path / "sum.json").read_text())["readers"]["mapping"]
    assert (r["inputs"], r["shards"], r["stale_shards"]) == (40, 2, 1)
    (shards / "copy.json").write_text((shards / files[1]).read_text())
    assert fuzz_campaign.main([*common, "--summary"]) == 2
    assert "both read input 10 of mapping, seed 4" in capsys.readouterr().err


def test_the_digest_follows_the_code_and_the_seeds(tmp_path, corpus):
    code = fuzz_shards.code_digest(("mcap",))
    assert code == fuzz_shards.code_digest(("mcap",))
    seeds = fuzz_campaign.seed_files(fuzz.targets(corpus)["mapping"])
    d = fuzz_shards.target_digest(seeds, code)
    copy = tmp_path / seeds[-1].name
    copy.write_bytes(seeds[-1].read_bytes() + b"\n# changed\n")
    assert fuzz_shards.target_digest([*seeds[:-1], copy], code) != d
    assert fuzz_shards.target_digest(seeds, "x" * 64) != d


def test_a_change_to_one_format_leaves_the_others_campaigns_current(tmp_path):
    import shutil

    root = tmp_path / "checkout"
    for entry in fuzz_shards.DIGESTED:
        src = fuzz.ROOT / entry
        (root / entry).parent.mkdir(parents=True, exist_ok=True)
        (shutil.copytree if src.is_dir() else shutil.copyfile)(src, root / entry)
    formats = {"mcap": ("mcap",), "ros1": ("ros1",), "ros2-mcap": ("ros2", "mcap")}

    def digests():
        return {t: fuzz_shards.code_digest(f, root) for t, f in formats.items()}

    before = digests()
    assert before == {t: fuzz_shards.code_digest(f) for t, f in formats.items()}
    (root / "replay/readers/rosbag1.py").write_text("# fixed\n", encoding="utf-8")
    after = digests()
    assert after["mcap"] == before["mcap"] and after["ros2-mcap"] == before["ros2-mcap"]
    assert after["ros1"] != before["ros1"]
    (root / "replay/readers/mcap.py").write_text("# fixed\n", encoding="utf-8")
    again = digests()
    assert again["ros1"] == after["ros1"] and again["mcap"] != after["mcap"]
    assert again["ros2-mcap"] != after["ros2-mcap"]  # a ROS2 bag in MCAP storage reads MCAP
    (root / "replay/readers/assemble.py").write_text("# shared\n", encoding="utf-8")
    assert all(v != again[k] for k, v in digests().items())


def test_the_committed_campaign_figures_are_the_sum_of_the_committed_shards():
    # benchmarks/fuzz_campaign.json is what --summary made of benchmarks/fuzz_shards/ when it ran;
    # recomputed here at the digests it names (a later change to a reader makes them stale, not wrong)
    bench = fuzz.ROOT / "benchmarks"
    written = bench / "fuzz_campaign.json"
    if not written.is_file():
        pytest.skip("no campaign has been summed yet (make fuzz)")
    doc = json.loads(written.read_text())
    digests = {name: r["digest"] for name, r in doc["readers"].items()}
    again = fuzz_shards.summary(bench / "fuzz_shards", digests, fuzz.BINARY)
    keys = ("inputs", "ok", "handled", "unhandled", "shards", "goal_met")
    for name, r in doc["readers"].items():
        assert {k: again["readers"][name][k] for k in keys} == {k: r[k] for k in keys}, name
    assert again["goal_met"] == doc["goal_met"] and again["total_inputs"] == doc["total_inputs"]


# --------------------------------------------------------------------------- format by content and name

_GARBAGE = bytes(random.Random(16).randbytes(4096))


@pytest.mark.parametrize(
    ("name", "expected"),
    [
        ("x.bag", "not a ROS1 bag: it does not start with #ROSBAG V2.0"),
        ("x.mcap", "not an MCAP file"),
        ("x.db3", "not an sqlite3 database"),
        ("x.parquet", "not a Parquet file"),
        ("x.csv", "a binary file, not a text table"),
        ("x", "a binary file, not a text table"),
    ],
)
def test_a_name_that_promises_a_format_is_held_to_it(tmp_path, name, expected):
    p = tmp_path / name
    p.write_bytes(_GARBAGE)
    with pytest.raises(LogReadError) as err:
        open_log(p)
    msg = str(err.value)
    assert expected in msg
    assert "CSV" not in msg.split(":", 2)[-1].replace("CSV, Parquet", "")  # never a CSV parse error
    assert "\n" not in msg and msg.isprintable() and "\\x" not in msg and str(p) in msg


def test_a_text_table_named_bag_is_not_read_as_csv(tmp_path):
    p = tmp_path / "t.bag"
    p.write_text("time,Fx\n0.0,1.0\n")
    with pytest.raises(LogReadError, match="not a ROS1 bag"):
        detect_format(p)


def test_content_wins_over_the_name(tmp_path):
    src = Path(__file__).parents[2] / "fixtures" / "comanip_short.mcap"
    p = tmp_path / "really_mcap.bag"
    p.write_bytes(src.read_bytes())
    assert detect_format(p) == "mcap"
    assert open_log(p).streams


def test_a_few_stray_control_bytes_leave_a_table_a_table(tmp_path):
    p = tmp_path / "t.csv"
    p.write_bytes(b"time,Fx\n" + b"".join(b"%d.0,1.0\n" % i for i in range(2000)) + b"\x05")
    assert detect_format(p) == "csv"


def test_unsupported_ros1_version_echoes_no_bytes(tmp_path):
    p = tmp_path / "old.bag"
    p.write_bytes(b"#ROSBAG V\xff\xfe\x00\n" + _GARBAGE)
    with pytest.raises(LogReadError) as err:
        detect_format(p)
    assert "not supported" in str(err.value) and str(err.value).isprintable()


# --------------------------------------------------------------------------- ROS2 metadata and storage


def _bag(tmp_path: Path, corpus: Path, kind: str = "sqlite3") -> Path:
    import shutil

    dst = tmp_path / f"bag_{kind}"
    shutil.copytree(corpus / f"synthetic_ros2_{kind}", dst)
    return dst


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        (b"rosbag2_bagfile_information:\n  version: 9\n\xff\xfe", "not UTF-8 text"),
        (b"rosbag2_bagfile_information: [\n  version: 9\n", "not valid YAML"),
        (b"- 1\n- 2\n", "no rosbag2_bagfile_information"),
        (b"rosbag2_bagfile_information:\n  version: [9]\n", "version"),
    ],
)
def test_a_damaged_metadata_yaml_is_one_line(tmp_path, corpus, text, expected):
    bag = _bag(tmp_path, corpus)
    (bag / "metadata.yaml").write_bytes(text)
    with pytest.raises(LogReadError) as err:
        open_log(bag)
    msg = str(err.value)
    assert expected in msg and "\n" not in msg and "metadata.yaml" in msg


def test_a_metadata_entry_of_the_wrong_shape_is_named(tmp_path, corpus):
    bag = _bag(tmp_path, corpus)
    meta = bag / "metadata.yaml"
    text = meta.read_text().replace("topic_metadata:", "topic_metadatum:", 1)
    meta.write_text(text)
    with pytest.raises(LogReadError, match=r"topics_with_message_count\[0\]: has no topic_metadata"):
        open_log(bag)


@pytest.mark.parametrize("kind", ["sqlite3", "mcap"])
def test_a_message_count_the_bag_cannot_hold_sizes_nothing(tmp_path, corpus, kind):
    # the arrays are sized by metadata.yaml's counts: 10^12 would ask for terabytes
    bag = _bag(tmp_path, corpus, kind)
    meta = bag / "metadata.yaml"
    before = open_log(bag)
    text, n = re.subn(r"message_count: \d+", "message_count: 1000000000000", meta.read_text())
    assert n >= 2
    meta.write_text(text)
    after = open_log(bag)
    assert sorted(after.streams) == sorted(before.streams)
    for name, s in before.streams.items():
        np.testing.assert_array_equal(after.streams[name].values, s.values)


def test_a_damaged_sqlite_file_is_a_log_read_error(tmp_path, corpus):
    bag = _bag(tmp_path, corpus)
    db = next(bag.glob("*.db3"))
    data = bytearray(db.read_bytes())
    data[100:4096] = b"\xff" * (4096 - 100)  # the schema page
    db.write_bytes(bytes(data))
    for salvage in (False, True):
        try:
            open_log(bag, salvage=salvage)
        except LogReadError as exc:
            assert "\n" not in str(exc)


# --------------------------------------------------------------------------- recorded inputs


def _regressions() -> list:
    cases = []
    for info_path in sorted(REGRESSIONS.glob("*/*.case.json")):
        info = json.loads(info_path.read_text())
        cases.append(pytest.param(info_path, id=f"{info['target']}/{info_path.stem}"))
    return cases


@pytest.fixture(scope="module")
def worker(tmp_path_factory):
    with fuzz.Worker(tmp_path_factory.mktemp("fuzz-worker-corpus")) as w:
        yield w


@pytest.mark.parametrize("info_path", _regressions())
def test_recorded_input(info_path: Path, worker):
    info = json.loads(info_path.read_text())
    res = worker.run(info["target"], info_path.parent / info["input"], deadline=60)
    assert res["outcome"] != fuzz.UNHANDLED, res


# --------------------------------------------------------------------------- mapping values of any type


def _toml(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    return "{" + ", ".join(f"{k} = {_toml(x)}" for k, x in v.items()) + "}"


_KEYS = ["name", "topic", "columns", "units", "scale", "time", "field", "frame", "clock_offset_s"]
_TABLE_KEYS = ["time_column", "time_unit", "rate_hz"]
_scalar = st.one_of(
    st.booleans(), st.integers(), st.floats(allow_nan=False, allow_infinity=False), st.text(max_size=6)
)
_value = st.recursive(
    _scalar,
    lambda c: st.one_of(
        st.lists(c, max_size=3), st.dictionaries(st.sampled_from(_KEYS + _TABLE_KEYS), c, max_size=3)
    ),
    max_leaves=8,
)
_mapping = st.fixed_dictionaries(
    {},
    optional={
        "time": st.one_of(_value, st.sampled_from(["header", "log"])),
        "clock_offset_s": _value,
        "stream": st.one_of(_value, st.lists(st.dictionaries(st.sampled_from(_KEYS), _value, max_size=5))),
        "table": st.one_of(_value, st.dictionaries(st.sampled_from(_TABLE_KEYS), _value, max_size=3)),
    },
)


@settings(max_examples=400, deadline=None, suppress_health_check=list(HealthCheck))
@given(_mapping)
def test_a_mapping_with_values_of_any_type_is_read_or_refused_in_one_line(tmp_path_factory, doc):
    p = tmp_path_factory.mktemp("mapping") / "m.toml"
    p.write_text("\n".join(f"{k} = {_toml(v)}" for k, v in doc.items()) + "\n")
    try:
        load_mapping(p)
    except LogReadError as exc:
        assert "\n" not in str(exc) and str(p) in str(exc)
