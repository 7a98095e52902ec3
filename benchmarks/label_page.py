"""Benchmark: the labelling page opening a 10-minute, 1 kHz, 12-channel log in headless Chromium.

Run: ``.venv/bin/python benchmarks/label_page.py [--repeats 7] [--out benchmarks/label_page.json]``.

The log is ``replay.testing.synthetic.comanipulation_like(duration_s=600)`` (``human/wrench`` and
``robot/wrench``, 6 columns each at 1 kHz: 7.2 M values; a 100 Hz ``object/pose``), written
as MCAP and served by ``replay.labeling.server`` with all 12 wrench columns plotted. Each
repeat opens the page in a fresh browser context and reads the page's own mark of its first
full draw (every plot, the labels and the top view drawn; ms from navigation start,
``performance.now()``); the median is reported, with the bytes the page fetched for it and
the time a zoom-in step takes to bring every plot's finer envelope.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from replay.labeling.browser import CHROMIUM as _CHROMIUM  # noqa: E402
from replay.labeling.browser import CHROMIUM_ARGS  # noqa: E402
from replay.labeling.logview import Panel  # noqa: E402
from replay.labeling.server import make_server  # noqa: E402
from replay.readers.writers import write_mcap  # noqa: E402
from replay.testing.synthetic import comanipulation_like  # noqa: E402

CHROMIUM = str(_CHROMIUM)
ARGS = list(CHROMIUM_ARGS)
STALE = """() => { const S = window.__labelPage, w = S.view.t1 - S.view.t0;
  return S.panels.every(p => p.fetched && p.fetched.t0 <= S.view.t0 + 1e-9 && p.fetched.t1 >= S.view.t1 - 1e-9
    && (p.fetched.mode === 'full' || (p.fetched.t1 - p.fetched.t0) / w <= 3.5)); }"""
BYTES = "() => performance.getEntriesByType('resource').reduce((n, e) => n + e.encodedBodySize, 0)"


def measure(url: str, repeats: int) -> dict:
    from playwright.sync_api import sync_playwright

    draws, walls, fetched, zooms = [], [], [], []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        version = browser.version
        for _ in range(repeats + 1):  # the first is a warm-up (browser start, server caches)
            ctx = browser.new_context(viewport={"width": 1400, "height": 1000})
            page = ctx.new_page()
            t0 = time.perf_counter()
            page.goto(url)
            page.wait_for_selector("body[data-ready='1']", timeout=60_000)
            walls.append((time.perf_counter() - t0) * 1e3)
            draws.append(page.evaluate("window.__labelPage.firstFullDraw"))
            fetched.append(page.evaluate(BYTES))
            span = page.evaluate("window.__labelPage.view.t1 - window.__labelPage.view.t0")
            t1 = time.perf_counter()
            page.keyboard.press("+")
            page.wait_for_function(
                "s => window.__labelPage.view.t1 - window.__labelPage.view.t0 < 0.75 * s", arg=span
            )
            page.wait_for_function(STALE)
            zooms.append((time.perf_counter() - t1) * 1e3)
            ctx.close()
        browser.close()
    draws, walls, fetched, zooms = draws[1:], walls[1:], fetched[1:], zooms[1:]
    return {
        "browser": f"Chromium {version} (headless, /usr/bin/chromium)",
        "first_full_draw_ms": [round(x, 1) for x in draws],
        "median_first_full_draw_ms": round(statistics.median(draws), 1),
        "median_wall_ms_goto_to_drawn": round(statistics.median(walls), 1),
        "median_bytes_fetched": int(statistics.median(fetched)),
        "median_zoom_in_update_ms": round(statistics.median(zooms), 1),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--duration", type=float, default=600.0, help="log length (s)")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "label_page.json")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        log = comanipulation_like(duration_s=args.duration, seed=0, log_id="bench-10min")
        path = Path(tmp) / "bench.mcap"
        write_mcap(log, path)
        t0 = time.perf_counter()
        panels = [Panel("human/wrench", ()), Panel("robot/wrench", ())]  # all 12 columns plotted
        srv = make_server([path], Path(tmp) / "labels", "bench", port=0, streams=panels)
        open_s = time.perf_counter() - t0
        threading.Thread(target=srv.serve_forever, daemon=True).start()
        try:
            res = measure(srv.url, args.repeats)
        finally:
            srv.shutdown()
            srv.server_close()
        size = path.stat().st_size
    wrench = [s for s in log.streams.values() if s.name.endswith("/wrench")]
    out = {
        "benchmark": "label page: first full draw of a 10-minute 1 kHz 12-channel log",
        "command": "python benchmarks/label_page.py",
        "log": {
            "duration_s": args.duration,
            "channels": sum(s.values.shape[1] for s in wrench),
            "rate_hz": 1000,
            "values": int(sum(s.values.size for s in wrench)),
            "mcap_bytes": size,
        },
        "server_open_s": round(open_s, 2),
        "repeats": args.repeats,
        **res,
        "target_ms": 2000,
        "machine": {
            "cores": os.cpu_count(),
            "python": platform.python_version(),
            "git": subprocess.run(
                ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True
            ).stdout.strip(),
        },
    }
    args.out.write_text(json.dumps(out, indent=2) + "\n")
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
