"""``replay demo``: the main job on the bundled fixtures.

Until the replay engine lands this is the log I/O round: every fixture under
``fixtures/`` is read, converted to every output format, and each copy is read back,
checked equal to the original and inspected. The summary is written to
``DIR/summary.json``.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

from .readers import inspect_log, open_log
from .readers.writers import FORMATS, write_log

FIXTURES = Path(__file__).resolve().parent.parent / "fixtures"
SUFFIX = {"mcap": ".mcap", "ros1": ".bag", "ros2": "", "parquet": ".parquet"}


def fixture_logs(root: Path = FIXTURES) -> list[Path]:
    """The bundled fixture logs (one file, or bag directory, each)."""
    if not root.is_dir():
        raise FileNotFoundError(f"{root}: the fixtures directory is missing")
    return sorted(
        p
        for p in root.iterdir()
        if p.suffix in (".mcap", ".bag", ".parquet", ".csv") or (p / "metadata.yaml").is_file()
    )


def run_demo(out: Path) -> Iterator[str]:
    out.mkdir(parents=True, exist_ok=True)
    summary = []
    for src in fixture_logs():
        log = open_log(src)
        yield f"{src.name}: {len(log.streams)} streams, {sum(len(s) for s in log.streams.values())} samples"
        for fmt in FORMATS:
            dst = out / f"{src.stem}-{fmt}{SUFFIX[fmt]}"
            write_log(log, dst, fmt)
            back = open_log(dst)
            same = back == log
            info = inspect_log(dst)
            summary.append(
                {
                    "source": src.name,
                    "format": fmt,
                    "path": str(dst),
                    "equal": same,
                    "streams": info["streams"],
                }
            )
            yield f"  -> {dst.name:40s} read back {'equal' if same else 'DIFFERENT'}"
            if not same:
                raise RuntimeError(f"{dst}: reading back did not give the log that was written")
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    yield f"summary: {out / 'summary.json'}"
