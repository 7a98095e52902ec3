"""The labelling server's HTTP API: token and Host rules, 404s, validated bodies, saves and conflicts."""

from __future__ import annotations

import http.client
import json
import threading

import numpy as np
import pytest

from replay.labeling import LabelStore
from replay.labeling.envelope import envelope
from replay.labeling.logview import Panel
from replay.labeling.server import make_server
from replay.log import TWIST_COLUMNS, TWIST_UNITS, Stream
from replay.readers.writers import write_mcap
from replay.testing.synthetic import comanipulation_like


def _logs(folder):
    """A co-manipulation log with a twist and a goal, and a reaching log with one wrench only."""
    log = comanipulation_like(2.0, seed=3, log_id="comanip-a")
    t = log["object/pose"].t_ns
    goal = np.tile([0.9, 0.1, 0.2], (len(t), 1))
    goal[: len(t) // 2] = np.nan  # no goal in the first second
    extra = {
        "object/twist": Stream("object/twist", t, np.full((len(t), 6), 0.25), TWIST_COLUMNS, TWIST_UNITS),
        "command/target": Stream("command/target", t, goal, ("x", "y", "z"), ("m",) * 3, "world"),
    }
    task = {
        "box": {"size_m": [0.4, 0.2, 0.1], "handle_offset_m": 0.2},
        "objects": {"A": [0.55, 0.4, 0.2]},
        "workspace": {"x_m": [0.3, 0.8], "y_m": [-0.4, 0.4]},
    }
    meta = {**log.metadata, "scenario": "comanipulation", "scenario_description": task}
    a = log.replace(streams={**log.streams, **extra}, metadata=meta)
    r = comanipulation_like(1.0, seed=4, log_id="reach-b")
    b = r.replace(
        streams={"human/wrench": r["human/wrench"]}, metadata={**r.metadata, "scenario": "reaching"}
    )
    paths = [folder / "a.mcap", folder / "b.mcap"]
    write_mcap(a, paths[0])
    write_mcap(b, paths[1])
    return paths, a


class Client:
    def __init__(self, srv):
        self.host, self.port = srv.server_address[:2]
        self.srv = srv

    def call(self, method, path, body=None, headers=None, raw=None):
        conn = http.client.HTTPConnection("127.0.0.1", self.port, timeout=20)
        hdrs = {"Host": f"127.0.0.1:{self.port}", **(headers or {})}
        data = raw if raw is not None else (None if body is None else json.dumps(body).encode())
        if data is not None:
            hdrs.setdefault("Content-Type", "application/json")
        conn.request(method, path, body=data, headers=hdrs)
        r = conn.getresponse()
        payload = r.read()
        conn.close()
        ctype = r.getheader("Content-Type") or ""
        return r.status, (json.loads(payload) if ctype.startswith("application/json") else payload), r

    def get(self, path, **kw):
        return self.call("GET", path, **kw)


def _serve(srv):
    th = threading.Thread(target=srv.serve_forever, daemon=True)
    th.start()
    return Client(srv)


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    return _logs(tmp_path_factory.mktemp("label-logs"))


@pytest.fixture
def api(logs, tmp_path):
    paths, _ = logs
    srv = make_server(paths, tmp_path / "labels", "alice", port=0, streams=[Panel("human/wrench", ("fz",))])
    client = _serve(srv)
    yield client
    srv.shutdown()
    srv.server_close()


def _seg(log, a_s, b_s, label, **kw):
    return {
        "start_ns": log.start_ns + int(a_s * 1e9),
        "end_ns": log.start_ns + int(b_s * 1e9),
        "label": label,
        **kw,
    }


def test_loopback_needs_no_token_but_a_loopback_host_name(api):
    status, body, _ = api.get("/api/logs")
    assert status == 200 and [lg["log_id"] for lg in body["logs"]] == ["comanip-a", "reach-b"]
    status, body, _ = api.get("/api/logs", headers={"Host": f"evil.example:{api.port}"})
    assert status == 403 and "loopback" in body["error"]  # DNS rebinding is refused


def test_off_loopback_every_request_needs_the_token(logs, tmp_path):
    srv = make_server(logs[0], tmp_path / "labels", "alice", host="0.0.0.0", port=0)
    api = _serve(srv)
    try:
        token = srv.token
        assert token and len(token) >= 24 and f"?token={token}" in srv.url
        for path in ("/", "/app.js", "/api/logs", "/api/log/0/meta"):
            status, body, _ = api.get(path)
            assert status == 401 and "token" in body["error"], path
        assert api.get("/api/logs", headers={"X-Replay-Token": token + "x"})[0] == 401
        assert api.get("/api/logs", headers={"X-Replay-Token": token})[0] == 200
        assert api.get("/api/logs", headers={"X-Replay-Token": token, "Cookie": 'a="b;;\\'})[0] == 200
        assert api.get(f"/api/logs?token={token}")[0] == 200
        status, _, resp = api.get(f"/?token={token}")
        cookie = resp.getheader("Set-Cookie")
        assert status == 200 and "HttpOnly" in cookie and "SameSite=Strict" in cookie
        assert api.get("/api/logs", headers={"Cookie": cookie.split(";")[0]})[0] == 200
    finally:
        srv.shutdown()
        srv.server_close()


def test_logs_are_addressed_by_index_only(api):
    status, body, _ = api.get("/api/log/2/meta")
    assert status == 404 and "logs 0 to 1" in body["error"]
    for path in (
        "/api/log/-1/meta",
        "/api/log/0/../../etc/passwd",
        "/api/log/a.mcap/meta",
        "/../server.py",
        "/static/app.js",
        "/app.js/../server.py",
        "/etc/passwd",
    ):
        assert api.get(path)[0] == 404, path
    assert api.call("DELETE", "/api/log/0/labels")[0] == 405
    status, page, resp = api.get("/")
    assert (
        status == 200
        and b'src="app.js"' in page
        and "default-src 'self'" in resp.getheader("Content-Security-Policy")
    )


def test_meta_panels_and_label_set_from_the_scenario(api):
    _, meta, _ = api.get("/api/log/0/meta")
    panels = [(p["stream"], p["columns"]) for p in meta["panels"]]
    assert panels == [
        ("human/wrench", ["fz"]),
        ("robot/wrench", ["fx", "fy"]),
        ("object/twist", ["vx", "vy"]),
    ]
    assert meta["label_set"]["name"] == "comanipulation" and meta["top_view"]["goal"] == "command/target"
    top = meta["top_view"]
    assert top["box_m"] == [0.4, 0.2] and top["handles_m"] == {"human": [0.2, 0.0], "robot": [-0.2, 0.0]}
    assert top["places"] == {"A": [0.55, 0.4]} and top["workspace"] == [0.3, 0.8, -0.4, 0.4]
    assert top["bounds"]["xmax"] >= 0.8 and top["bounds"]["ymin"] <= -0.4
    _, meta_b, _ = api.get("/api/log/1/meta")
    assert meta_b["label_set"]["name"] == "reaching" and meta_b["top_view"]["pose"] is None
    assert int(meta["origin_ns"]) > 2**53  # sent as a string: exact


def test_envelope_and_frame(api, logs):
    _, log = logs
    w = log["human/wrench"]
    status, env, _ = api.get("/api/log/0/envelope?stream=human/wrench&columns=fx,fy&t0=0&t1=2&n=100")
    ref = envelope(w.t_ns, w.values[:, :2], log.start_ns, log.start_ns + 2 * 10**9, 100)
    assert status == 200 and env["mode"] == "envelope" and len(env["t"]) == 100
    np.testing.assert_allclose(env["max"][1], ref.hi[:, 1], atol=1e-6)
    _, full, _ = api.get("/api/log/0/envelope?stream=human/wrench&t0=0.5&t1=0.55&n=100")
    assert full["mode"] == "full" and full["count"] == 50 and len(full["min"]) == 6
    assert api.get("/api/log/0/envelope?stream=nope&t0=0&t1=1&n=10")[0] == 404
    for q in (
        "stream=human/wrench&t0=1&t1=0&n=10",
        "stream=human/wrench&t0=0&t1=1&n=x",
        "stream=human/wrench&t0=nan&t1=1&n=10",
        "stream=human/wrench&t1=1&n=10",
        "stream=human/wrench&columns=qq&t0=0&t1=1&n=10",
    ):
        status, body, _ = api.get(f"/api/log/0/envelope?{q}")
        assert status == 400 and body["error"], q
    _, early, _ = api.get("/api/log/0/frame?t=0.2")
    _, late, _ = api.get("/api/log/0/frame?t=1.5")
    i = int(np.searchsorted(w.t_ns, log.start_ns + int(1.5e9), side="right")) - 1
    assert late["human"]["fx"] == pytest.approx(w.values[i, 0]) and late["box"]["yaw"] is not None
    assert early["goal"] is None and late["goal"] == {"x": 0.9, "y": 0.1, "yaw": 0.0}
    _, frame_b, _ = api.get("/api/log/1/frame?t=0.5")
    assert frame_b["box"] is None and frame_b["robot"] is None and frame_b["human"] is not None


@pytest.mark.parametrize(
    "raw,ctype,status,needle",
    [
        (b"{not json", "application/json", 400, "not JSON"),
        (b"[1, 2]", "application/json", 400, "JSON object"),
        (b'{"segments": []}', "application/json", 400, "based_on_version: missing"),
        (b'{"based_on_version": 0, "segments": [], "x": 1}', "application/json", 400, "unknown field 'x'"),
        (b'{"based_on_version": -1, "segments": []}', "application/json", 400, "based_on_version"),
        (b'{"based_on_version": 0, "segments": {}}', "application/json", 400, "not a list"),
        (
            b'{"based_on_version": 0, "segments": [{"start_ns": 1.5, "end_ns": 2, "label": "WH"}]}',
            "application/json",
            400,
            "segments[0].start_ns: must be an integer",
        ),
        (
            b'{"based_on_version": 0, "segments": [{"start_ns": "1", "end_ns": 2}]}',
            "application/json",
            400,
            "segments[0].label: missing",
        ),
        (b'{"based_on_version": 0, "segments": []}', "text/plain", 415, "application/json"),
    ],
)
def test_malformed_bodies_are_refused_with_a_message(api, raw, ctype, status, needle):
    got, body, _ = api.call("PUT", "/api/log/0/labels", raw=raw, headers={"Content-Type": ctype})
    assert got == status and needle in body["error"]
    assert LabelStore(api.srv.store.root).load("comanip-a", "alice").version == 0


def test_segments_are_checked_against_the_label_set_and_the_log(api, logs):
    _, log = logs
    cases = [
        ([_seg(log, 0.1, 0.2, "idle")], "not in the label set 'comanipulation'"),
        ([_seg(log, 0.1, 0.5, "WH"), _seg(log, 0.4, 0.6, "CD")], "overlaps"),
        ([_seg(log, 0.5, 0.2, "WH")], "ends before it starts"),
        ([_seg(log, 1.5, 9.0, "WH")], "outside the log"),
        ([_seg(log, 0.1, 0.2, "WH", confidence=1.5)], "confidence"),
    ]
    for segs, needle in cases:
        status, body, _ = api.call("PUT", "/api/log/0/labels", {"based_on_version": 0, "segments": segs})
        assert status == 400 and needle in body["error"], needle
    status, body, _ = api.call(
        "PUT", "/api/log/1/labels", {"based_on_version": 0, "segments": [_seg(log, 0, 0.1, "WH")]}
    )
    assert status == 400 and "'reaching'" in body["error"]


def test_save_bumps_the_store_version_and_a_stale_save_is_a_409(api, logs):
    _, log = logs
    store = LabelStore(api.srv.store.root)
    first = [_seg(log, 1.0, 1.5, "CD"), _seg(log, 0.1, 0.4, "WH", note="start")]
    exact = str(log.start_ns + 1_600_000_001)  # as the page sends them: digits, exact to the ns
    status, doc, _ = api.call("PUT", "/api/log/0/labels", {"based_on_version": 0, "segments": first})
    assert status == 200 and doc["version"] == 1
    saved = store.load("comanip-a", "alice")
    assert saved.version == 1 and [(s.label, s.annotator) for s in saved.segments] == [
        ("WH", "alice"),
        ("CD", "alice"),
    ]
    assert saved.segments[0].note == "start" and saved.label_set == "comanipulation"
    assert doc["segments"][0]["start_rel_ns"] == 100_000_000
    second = [*first, {"start_ns": exact, "end_ns": str(log.start_ns + 1_700_000_000), "label": "CP"}]
    status, doc, _ = api.call("PUT", "/api/log/0/labels", {"based_on_version": 1, "segments": second})
    assert (
        status == 200
        and doc["version"] == 2
        and store.load("comanip-a", "alice").segments[2].start_ns == int(exact)
    )
    # a second tab still on version 1
    status, body, _ = api.call("PUT", "/api/log/0/labels", {"based_on_version": 1, "segments": []})
    assert status == 409 and "version 2 was saved meanwhile" in body["error"]
    assert len(store.load("comanip-a", "alice").segments) == 3
    # undo: version 3 holds version 1's segments; an undo based on an old version is a 409 too
    status, doc, _ = api.call("POST", "/api/log/0/undo", {"based_on_version": 2})
    assert status == 200 and doc["version"] == 3 and len(doc["segments"]) == 2
    assert api.call("POST", "/api/log/0/undo", {"based_on_version": 2})[0] == 409
    assert api.get("/api/log/0/labels")[1]["version"] == 3


def test_writes_from_another_origin_and_oversized_bodies_are_refused(api):
    body = {"based_on_version": 0, "segments": []}
    status, msg, _ = api.call("PUT", "/api/log/0/labels", body, headers={"Origin": "http://evil.example"})
    assert status == 403 and "origin" in msg["error"]
    big = {"Content-Length": str(3 * 1024 * 1024)}  # refused before a byte of it is read
    status, msg, _ = api.call("PUT", "/api/log/0/labels", raw=b"{}", headers=big)
    assert status == 413 and "at most" in msg["error"]


def test_the_rrd_link_streams_a_rerun_recording_with_the_saved_labels(api, logs):
    _, log = logs
    api.call("PUT", "/api/log/1/labels", {"based_on_version": 0, "segments": [_seg(log, 0, 0.1, "idle")]})
    status, data, resp = api.get("/api/log/1/rrd")
    assert status == 200 and data[:4] == b"RRF2"
    assert 'filename="reach-b.rrd"' in resp.getheader("Content-Disposition")
    assert (api.srv._rrd_dir / "1-v1.rrd").is_file()  # made from label version 1
    assert api.get("/api/log/1/recording.rrd")[1] == data  # the name rerun opens from a URL; cached


def test_bad_start_up_arguments(logs, tmp_path):
    paths, _ = logs
    with pytest.raises(ValueError, match="also the id of another log"):
        make_server([paths[0], paths[0]], tmp_path, "alice", port=0)
    with pytest.raises(ValueError, match="not a safe name"):
        make_server(paths, tmp_path, "../bob", port=0)
    with pytest.raises(ValueError, match="no such stream"):
        make_server(paths[:1], tmp_path, "alice", port=0, streams=[Panel("nope", ())])
    with pytest.raises(ValueError, match="unknown label set"):
        make_server([paths[0]], tmp_path, "alice", port=0, label_set="nope")  # a typo is reported


def test_suggested_flags_survive_a_save(api, logs):
    _, log = logs
    segs = [_seg(log, 0.3, 0.4, "CD"), _seg(log, 0.1, 0.2, "WH", suggested=True)]
    api.call("PUT", "/api/log/0/labels", {"based_on_version": 0, "segments": segs})
    assert LabelStore(api.srv.store.root).load("comanip-a", "alice").suggested == (True, False)  # sorted
    assert [s["suggested"] for s in api.get("/api/log/0/labels")[1]["segments"]] == [True, False]


def test_the_command_prints_its_url_and_stops_on_ctrl_c(logs, tmp_path):
    import signal
    import subprocess
    import sys
    import urllib.request

    paths, _ = logs
    cmd = [sys.executable, "-m", "replay", "label", "serve", *map(str, paths), "--labels", str(tmp_path)]
    cmd += ["--annotator", "alice", "--port", "0", "--stream", "human/wrench:fz"]
    # a shell's background job ignores SIGINT, and a child inherits that: give the server the
    # default disposition, as an interactive terminal would, whatever ran the tests
    proc = subprocess.Popen(
        cmd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    try:
        line = proc.stdout.readline()
        assert "labelling 2 log(s) as alice: open http://127.0.0.1:" in line, proc.stderr.read()
        url = line.split("open ")[1].strip()
        with urllib.request.urlopen(url + "api/logs", timeout=10) as r:
            assert json.loads(r.read())["annotator"] == "alice"
        proc.send_signal(signal.SIGINT)
        # communicate drains both pipes while waiting (a child blocked on a full pipe never exits)
        _, stderr = proc.communicate(timeout=10)
        assert proc.returncode == 0 and "stopped" in stderr, stderr
    finally:
        if proc.poll() is None:
            proc.kill()
    bad = subprocess.run([*cmd[:-2], "--stream", "nope"], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "--stream nope: the log has no such stream" in bad.stderr
