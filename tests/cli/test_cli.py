"""The command line: JSON shape of `inspect`, `convert`, and one-line errors for bad input."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from typer.testing import CliRunner

from replay.cli import app
from replay.readers import open_log
from replay.readers.writers import write_mcap
from tests.conftest import real

runner = CliRunner()


def test_inspect_json_has_the_documented_shape(tmp_path, small_log):
    path = tmp_path / "s.mcap"
    write_mcap(small_log, path)
    res = runner.invoke(app, ["inspect", str(path), "--json"])
    assert res.exit_code == 0, res.output
    info = json.loads(res.stdout)
    assert set(info) == {
        "path",
        "format",
        "start_ns",
        "end_ns",
        "duration_s",
        "topics",
        "streams",
        "warnings",
    }
    assert info["format"] == "mcap"
    topics = {t["topic"]: t for t in info["topics"]}
    assert topics["/human/wrench"] == {
        "topic": "/human/wrench",
        "type": "geometry_msgs/msg/WrenchStamped",
        "count": 2000,
        "stream": "human/wrench",
    }
    streams = {s["name"]: s for s in info["streams"]}
    assert streams["object/pose"]["rate_hz"] == pytest.approx(100.0)
    assert streams["human/wrench"]["columns"] == ["fx", "fy", "fz", "tx", "ty", "tz"]
    assert info["duration_s"] == pytest.approx(2.0)  # the trial_end event closes the span


def test_inspect_real_ros1_bag():
    res = runner.invoke(app, ["inspect", str(real("ros1", "example.bag")), "--json"])
    assert res.exit_code == 0, res.output
    info = json.loads(res.stdout)
    assert info["format"] == "ros1"
    counts = {t["topic"]: t["count"] for t in info["topics"]}
    assert counts["/turtle1/cmd_vel"] == 357 and counts["/tf"] == 2688
    assert {s["name"] for s in info["streams"]} >= {"turtle1/cmd_vel", "turtle1/pose"}


def test_convert_then_read_back(tmp_path, small_log):
    src = tmp_path / "s.mcap"
    write_mcap(small_log, src)
    dst = tmp_path / "s.parquet"
    res = runner.invoke(app, ["convert", str(src), str(dst)])
    assert res.exit_code == 0, res.output
    assert open_log(dst) == small_log


@pytest.mark.parametrize(
    ("make", "expect"),
    [
        (lambda p: p.write_bytes(b""), "empty"),
        (lambda p: p.write_bytes(b"\x89MCAP0\r\n" + b"\x05" + (10**9).to_bytes(8, "little")), "byte 8"),
        (lambda p: p.write_text("time,Fx\n0.0,1.0\n0.1,oops\n"), "row 3"),
        (lambda p: None, "no such file"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(tmp_path, make, expect):
    path = tmp_path / "bad.log"
    make(path)
    proc = subprocess.run(
        [sys.executable, "-m", "replay", "inspect", str(path)], capture_output=True, text=True
    )
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and str(path) in lines[0] and expect in lines[0]
    assert "Traceback" not in proc.stderr


def test_convert_refuses_to_overwrite_its_input(tmp_path, small_log):
    src = tmp_path / "s.mcap"
    write_mcap(small_log, src)
    before = src.read_bytes()
    res = runner.invoke(app, ["convert", str(src), str(src)])
    assert res.exit_code == 2 and src.read_bytes() == before


def test_every_command_has_help():
    import typer.main

    group = typer.main.get_command(app)
    commands = []
    for name, cmd in sorted(group.commands.items()):
        sub = getattr(cmd, "commands", None)
        commands += [f"{name} {s}" for s in sorted(sub)] if sub else [name]
    # every command, the label group's included, and the ones each study added
    assert {"features", "train", "label serve", "label suggest", "label view", "run"} <= set(commands)
    assert len(commands) >= 21
    for cmd in commands:
        res = runner.invoke(app, [*cmd.split(), "--help"])
        assert res.exit_code == 0 and "Usage" in res.output, cmd
        # the help says what the command does, not only its options
        assert len(res.output.split("Options")[0].split("\n")) > 3, cmd


def test_tf_messages_become_one_stream_per_child_frame():
    from rosbags.highlevel import AnyReader

    path = real("ros1", "example.bag")
    # the reference: every transform in /tf and /tf_static, by child frame, read with rosbags
    ref: dict[str, list] = {}
    with AnyReader([path]) as reader:
        conns = [c for c in reader.connections if c.topic in ("/tf", "/tf_static")]
        for conn, _, raw in reader.messages(connections=conns):
            for tr in reader.deserialize(raw, conn.msgtype).transforms:
                ref.setdefault(tr.child_frame_id.lstrip("/"), []).append(
                    (tr.header.frame_id, tr.transform.translation.x, tr.transform.rotation.w)
                )
    log = open_log(path)
    tf = {n[3:]: log[n] for n in log.streams if n.startswith("tf/")}
    assert set(tf) == set(ref)
    for child, rows in ref.items():
        s = tf[child]
        assert s.columns == ("x", "y", "z", "qx", "qy", "qz", "qw") and s.frame == rows[0][0]
        assert sorted(s.column("x")) == sorted(r[1] for r in rows)
        assert sorted(s.column("qw")) == sorted(r[2] for r in rows)
