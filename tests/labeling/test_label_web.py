"""The labelling page in headless Chromium: keyboard marking, saving, editing, a second tab's conflict,
zooming to full resolution, playback, and the token off loopback."""

from __future__ import annotations

import threading

import numpy as np
import pytest
from playwright.sync_api import sync_playwright

from replay.labeling import LabelDoc, LabelStore
from replay.labeling.browser import CHROMIUM, CHROMIUM_ARGS
from replay.labeling.server import make_server
from replay.log import Segment, Stream
from replay.readers.writers import write_mcap
from replay.testing.synthetic import comanipulation_like

ARGS = list(CHROMIUM_ARGS)
pytestmark = pytest.mark.skipif(
    not CHROMIUM.exists(),
    reason="Debian's chromium is not installed at /usr/bin/chromium (.ci/run installs it)",
)
LOG_ID = "web-log"


@pytest.fixture(scope="module")
def log_path(tmp_path_factory):
    log = comanipulation_like(2.0, seed=5, log_id=LOG_ID)
    t = log["object/pose"].t_ns
    goal = Stream("command/target", t, np.tile([0.8, 0.3, 0.2], (len(t), 1)), ("x", "y", "z"), ("m",) * 3)
    log = log.replace(streams={**log.streams, "command/target": goal})
    path = tmp_path_factory.mktemp("web") / "trial.mcap"
    write_mcap(log, path)
    return path, log


@pytest.fixture(scope="module")
def browser():
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=str(CHROMIUM), args=ARGS)
        yield b
        b.close()


class Served:
    def __init__(self, srv, log):
        self.srv, self.log = srv, log
        self.store = LabelStore(srv.store.root)
        self.errors: list[str] = []

    def open(self, context):
        page = context.new_page()
        page.on("pageerror", lambda e: self.errors.append(f"pageerror: {e}"))
        page.on("console", lambda m: m.type == "error" and self.errors.append(f"console: {m.text}"))
        page.goto(self.srv.url)
        page.wait_for_selector("body[data-ready='1']", timeout=15_000)
        return page

    def expect_error(self, needle: str) -> None:
        """Forget the console errors a test provoked on purpose (the browser logs every 4xx)."""
        self.errors = [e for e in self.errors if needle not in e]

    def saved(self) -> LabelDoc:
        return self.store.load(LOG_ID, "alice")


def _serve(log_path, folder, host="127.0.0.1"):
    path, log = log_path
    srv = make_server([path], folder, "alice", host=host, port=0)
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    return srv, log


@pytest.fixture
def served(log_path, tmp_path, browser):
    srv, log = _serve(log_path, tmp_path / "labels")
    s = Served(srv, log)
    context = browser.new_context(viewport={"width": 1200, "height": 900})
    s.context = context
    yield s
    context.close()
    srv.shutdown()
    srv.server_close()
    assert not s.errors, s.errors  # no script errors, no CSP violations, no failed requests


def _keys(page, *keys):
    for k in keys:
        page.keyboard.press(k)


def _status(page, needle):
    page.wait_for_function("n => document.getElementById('status').textContent.includes(n)", arg=needle)
    return page.inner_text("#status")


def test_two_segments_marked_with_the_keyboard_are_saved_and_reload(served):
    page = served.open(served.context)
    span = (served.log.end_ns - served.log.start_ns) / 1e9  # the first view: the whole log
    # WH: [ at 0.2 s, ] two big steps later; CD: its label key starts it, ] five small steps later
    _keys(page, "Shift+ArrowRight", "[", "Shift+ArrowRight", "Shift+ArrowRight", "]", "h")
    _keys(page, "Shift+ArrowRight", "d", *["ArrowRight"] * 5, "]", "Control+s")
    _status(page, "saved version 1")
    cur, expected = 0.0, []
    for step in (0.1, 0.1, 0.1, 0.1):  # the same float arithmetic as the page's
        cur += span * step
        expected.append(round(cur * 1e9))
    for _ in range(5):
        cur += span * 0.01
    expected.append(round(cur * 1e9))
    o = served.log.start_ns
    doc = served.saved()
    assert doc.version == 1 and doc.label_set == "comanipulation"
    assert [(s.start_ns - o, s.end_ns - o, s.label, s.annotator) for s in doc.segments] == [
        (expected[0], expected[2], "WH", "alice"),
        (expected[3], expected[4], "CD", "alice"),
    ]
    page.reload()
    page.wait_for_selector("body[data-ready='1']")
    segs = page.evaluate("window.__labelPage.labels.segments.map(s => [s.start, s.end, s.label])")
    assert segs == [[expected[0], expected[2], "WH"], [expected[3], expected[4], "CD"]]
    assert page.inner_text("#version") == "v1"


def _x(page, t_s, span):
    """The page x (CSS px) of time t_s on the timeline (layout constants of timeline.js)."""
    box = page.locator("#timeline").bounding_box()
    return box["x"] + 84 + t_s / span * (box["width"] - 2 - 84 - 10), box["y"] + 1 + 13


def test_edit_delete_undo_and_undo_of_a_save(served):
    o = served.log.start_ns
    odd_end = o + 1_500_000_001  # a bound no page cursor makes: it must come back exactly
    v1 = (
        Segment(o + 100_000_000, o + 500_000_000, "WH", "alice"),
        Segment(o + 10**9, odd_end, "CD", "alice"),
    )
    served.store.save(LabelDoc(LOG_ID, "alice", v1, label_set="comanipulation"))
    page = served.open(served.context)
    labels = "window.__labelPage.labels.segments.map(s => s.label)"
    _keys(page, "Tab", "p")  # select the first segment, relabel it
    assert page.evaluate(labels) == ["CP", "CD"]
    _keys(page, "Tab", "Delete")
    assert page.evaluate(labels) == ["CP"]
    _keys(page, "Control+z")
    assert page.evaluate(labels) == ["CP", "CD"]
    # move the first segment's end to the cursor: to 1.2 s it would overlap CD (refused), to 0.6 s it may
    _keys(page, "Escape", "Tab", *["Shift+ArrowRight"] * 6, "]")
    _status(page, "not changed")
    _keys(page, "Shift+ArrowLeft", "Shift+ArrowLeft", "Shift+ArrowLeft", "]")
    # the mouse: click CD in the label lane, drag its start edge from 1.0 s to 0.8 s
    span = (served.log.end_ns - o) / 1e9
    page.mouse.click(*_x(page, 1.25, span))
    _status(page, "selected CD")
    page.mouse.move(*_x(page, 1.0, span))
    page.mouse.down()
    page.mouse.move(*_x(page, 0.9, span))
    page.mouse.move(*_x(page, 0.8, span))
    page.mouse.up()
    _keys(page, "Control+s")
    _status(page, "saved version 2")
    doc = served.saved()
    (cp, cd) = doc.segments
    assert (cp.label, cp.start_ns - o, cp.end_ns - o) == ("CP", 100_000_000, round(0.6000000000000001 * 1e9))
    assert cd.label == "CD" and cd.end_ns == odd_end and abs(cd.start_ns - o - 800_000_000) < 5_000_000
    page.click("#undosave")
    _status(page, "as version 3")
    assert served.saved().segments == v1 and page.evaluate(labels) == ["WH", "CD"]


def test_a_save_from_a_second_tab_is_a_conflict(served):
    tab_a, tab_b = served.open(served.context), served.open(served.context)
    _keys(tab_a, "Shift+ArrowRight", "[", "Shift+ArrowRight", "]", "h", "Control+s")
    _status(tab_a, "saved version 1")
    _keys(tab_b, *["Shift+ArrowRight"] * 5, "d", "Shift+ArrowRight", "]", "Control+s")
    text = _status(tab_b, "conflict")
    assert "based on version 0, but version 1 was saved meanwhile" in text
    doc = served.saved()
    assert doc.version == 1 and [s.label for s in doc.segments] == ["WH"]  # tab B overwrote nothing
    served.expect_error("status of 409 (Conflict)")
    tab_b.click("#reload")
    _status(tab_b, "loaded version 1")
    assert tab_b.evaluate("window.__labelPage.labels.segments.map(s => s.label)") == ["WH"]
    _keys(tab_b, "Home", *["Shift+ArrowRight"] * 5, "d", "Shift+ArrowRight", "]", "Control+s")
    _status(tab_b, "saved version 2")
    assert [s.label for s in served.saved().segments] == ["WH", "CD"]


PANEL_MODES = "window.__labelPage.panels.map(p => p.data && p.data.mode)"


def test_the_page_asks_for_envelopes_and_full_samples_only_when_zoomed_in(served):
    asked = []
    served.context.on("request", lambda r: "/envelope?" in r.url and asked.append(r.url))
    page = served.open(served.context)
    width = page.evaluate("document.getElementById('timeline').clientWidth")
    assert page.evaluate(PANEL_MODES) == ["envelope", "envelope"]
    assert all(len(t) <= width for t in page.evaluate("window.__labelPage.panels.map(p => p.data.t)"))
    _keys(page, "End", *["+"] * 7)  # 2 s / 128: ~16 ms, under the bucket count
    page.wait_for_function(f"() => {PANEL_MODES}.every(m => m === 'full')")
    view = page.evaluate("window.__labelPage.view")
    assert view["t1"] - view["t0"] < 0.02 and view["t1"] == pytest.approx(2.0)
    _keys(page, "0")
    page.wait_for_function(f"() => {PANEL_MODES}.every(m => m === 'envelope')")
    assert asked and all("stream=" in u and "n=" in u for u in asked)


def test_playback_moves_the_cursor_and_draws_the_top_view(served):
    page = served.open(served.context)
    _keys(page, ".")  # x2
    _status(page, "speed ×2")
    _keys(page, " ")
    page.wait_for_function("() => window.__labelPage.cursor > 0.3")
    _keys(page, " ")
    page.wait_for_function("() => window.__labelPage.frame && window.__labelPage.frame.t > 0.3")
    paused = page.evaluate("window.__labelPage.cursor")
    page.wait_for_timeout(150)
    assert page.evaluate("window.__labelPage.cursor") == paused
    frame = page.evaluate("window.__labelPage.frame")
    assert frame["goal"] == {"x": 0.8, "y": 0.3, "yaw": 0.0} and frame["box"] is not None
    counts = page.evaluate(
        """() => { const c = document.getElementById('top'), d = c.getContext('2d')
             .getImageData(0, 0, c.width, c.height).data; let blue = 0, red = 0;
           for (let i = 0; i < d.length; i += 4) {
             if (d[i] < 60 && d[i + 1] < 110 && d[i + 2] > 180) blue++;
             if (d[i] > 190 && d[i + 1] < 70 && d[i + 2] < 70) red++; }
           return [blue, red]; }"""
    )
    assert counts[0] > 20 and counts[1] > 20  # the human's arrow; the robot's arrow and goal


def test_off_loopback_the_page_works_with_its_token_only(log_path, tmp_path, browser):
    srv, _ = _serve(log_path, tmp_path / "labels", host="0.0.0.0")
    context = browser.new_context()
    try:
        page = context.new_page()
        bare = f"http://127.0.0.1:{srv.server_address[1]}/"
        assert page.goto(bare).status == 401
        page.goto(srv.url)
        page.wait_for_selector("body[data-ready='1']", timeout=15_000)
        _keys(page, "Shift+ArrowRight", "h", "Shift+ArrowRight", "]", "Control+s")
        _status(page, "saved version 1")
        assert LabelStore(tmp_path / "labels").load(LOG_ID, "alice").version == 1
    finally:
        context.close()
        srv.shutdown()
        srv.server_close()
