"""Benchmark: how long one read of a small public recording takes, file by file.

Run: ``.venv/bin/python benchmarks/read_small.py [--repeats 15] [--json FILE]``.

A user's first contact with the reader is ``replay inspect`` on a small bag, and a fuzz campaign
reads such files millions of times: the fixed cost of a read (opening the file, parsing its
metadata and message definitions, setting up the decoders) matters as much as its throughput.
Each file of ``../shared/realdata`` and ``fixtures/`` is read whole with ``open_log`` once to warm
the process up, then ``--repeats`` times; the median is printed per file, in milliseconds. To
compare two versions of the code, run it at each (``PYTHONPATH=<checkout>``) in turn on one
machine, and compare the ratios.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
REALDATA = ROOT.parent / "shared" / "realdata"


def files() -> list[Path]:
    """The public bags (ROS1 files, ROS2 bag folders) and the MCAP fixtures, with data in them."""
    out = sorted(p for p in (REALDATA / "ros1").glob("*.bag") if p.stat().st_size)
    out += sorted(d for d in (REALDATA / "ros2").glob("*") if d.is_dir())
    out += sorted((ROOT / "fixtures").glob("**/*.mcap"))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    import replay
    from replay.readers import LogReadError, open_log

    def read(f: Path) -> None:
        try:
            open_log(f)
        except LogReadError:  # a bag that is refused (wrong_rmw_test): the time to say so
            pass

    warnings.simplefilter("ignore")
    rows = {}
    for f in files():
        read(f)
        times = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            read(f)
            times.append(time.perf_counter() - t0)
        name = f.relative_to(REALDATA if f.is_relative_to(REALDATA) else ROOT).as_posix()
        rows[name] = round(statistics.median(times) * 1e3, 2)
        print(f"{name:45s} {rows[name]:8.2f} ms", flush=True)
    doc = {"code": str(Path(replay.__file__).parent), "repeats": args.repeats, "median_ms": rows}
    if args.json:
        args.json.write_text(json.dumps(doc, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
