"""Benchmark: a fuzz campaign over every reader (``replay.testing.fuzz``), counted per reader.

Run: ``nice .venv/bin/python benchmarks/fuzz.py [--minutes 9] [--seed 1] [--out benchmarks/fuzz.json]``.

Each reader gets the same share of the time budget (or ``--inputs`` each, whichever ends
first); the JSON holds, per reader, the inputs read, their outcomes (ok / handled /
unhandled), the seconds, the rate, and what 10^6 inputs would take at that rate on one core,
with the command that made it. Unhandled inputs are recorded under ``--record`` (default: a
temporary folder, not the regression folder, so that a benchmark never adds tests).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from replay.testing import fuzz  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, default=9.0, help="wall time for the whole campaign")
    ap.add_argument("--inputs", type=int, default=1_000_000, help="at most this many per reader")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--targets", default="", help="comma-separated (default: all)")
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "fuzz.json")
    ap.add_argument("--record", type=Path, default=None, help="where unhandled inputs go")
    args = ap.parse_args(argv)
    record = args.record or Path(tempfile.mkdtemp(prefix="replay-fuzz-unhandled-"))
    print(f"unhandled inputs go to {record}", flush=True)
    names = [n for n in args.targets.split(",") if n] or None
    t0 = time.monotonic()
    rep = fuzz.campaign(
        args.inputs,
        args.seed,
        record,
        names,
        progress=lambda s: print(s, flush=True),
        time_budget_s=args.minutes * 60,
    )
    wall = time.monotonic() - t0
    readers = {}
    for name, counts in rep.counts.items():
        n = sum(counts.values())
        secs = rep.seconds[name]
        rate = n / secs if secs else 0.0
        readers[name] = {
            "inputs": n,
            **counts,
            "seconds": secs,
            "inputs_per_s": round(rate, 1),
            "hours_for_1e6": round(1e6 / rate / 3600, 1) if rate else None,
            "binary": name in fuzz.BINARY,
        }
    doc = {
        "command": "nice .venv/bin/python benchmarks/fuzz.py " + " ".join(argv or sys.argv[1:]),
        "seed": args.seed,
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "machine": f"{os.cpu_count()} cores, Python {platform.python_version()}, one worker process",
        "wall_seconds": round(wall, 1),
        "total_inputs": sum(r["inputs"] for r in readers.values()),
        "total_unhandled": sum(r["unhandled"] for r in readers.values()),
        "readers": readers,
        "unhandled": [{k: v for k, v in u.items() if k != "recorded"} for u in rep.unhandled[:200]],
    }
    args.out.write_text(json.dumps(doc, indent=1) + "\n")
    print(json.dumps({k: doc[k] for k in ("wall_seconds", "total_inputs", "total_unhandled")}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
