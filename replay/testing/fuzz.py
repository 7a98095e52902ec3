"""A mutation fuzzer for the readers: no input may crash one.

Each *target* is one reader and its seed corpus (our fixtures, files our writers make from a
synthetic log, the public bags in ``../shared/realdata``). An input is a seed with a few
mutations (bit flips, overwritten spans, truncations, inserted bytes, duplicated spans),
chosen by a ``random.Random`` seeded from ``(seed, target, index)``, so input ``i`` of a
campaign is the same bytes on every machine and can be made again alone.

Inputs are read in a worker process with a deadline per input (a hang is a failure) and its
address space capped (``RLIMIT_AS``: what the worker maps at rest, plus 2 GiB, plus the
input's size), so that an allocation driven by a length field shows up as a ``MemoryError``.
Each outcome is one of

- ``ok``: a ``Log`` (or, for the mapping, label and body targets, their parsed value);
- ``handled``: the reader's own error (``LogReadError``; ``BadBody`` for request bodies),
  whose message is one printable line naming the file, echoing none of its raw bytes;
- ``unhandled``: anything else: another exception, a multi-line message, raw bytes in it, a
  hang, a ``MemoryError``, a traceback printed to stderr.

Every unhandled input is copied, with a ``.json`` of its exception and where it was raised,
into the output folder (``--out``), one folder per target; ``tests/readers/test_fuzz.py``
replays those under ``tests/readers/fuzz_regressions/``.

    python -m replay.testing.fuzz --inputs 100000 --seed 1 --out tests/readers/fuzz_regressions

``--jobs N`` reads with N processes at once. The long campaign of 10^6 inputs per reader is read
in shards that add up across runs: ``replay.testing.fuzz_campaign`` (``make fuzz``).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import multiprocessing as mp
import os
import random
import re
import resource
import shutil
import sys
import tempfile
import time
import traceback
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .fuzz_shards import OUTCOMES, merge_ranges

ROOT = Path(__file__).resolve().parents[2]
FIXTURES = ROOT / "fixtures"
REALDATA = ROOT.parent / "shared" / "realdata"
DEADLINE_S = 10.0  # per input; a read of the largest seed takes well under a second
RETRY_S = 120.0  # an input past its deadline is read again alone, this long, before it is a hang
HEADROOM = 2 << 30  # bytes of address space a read may take beyond the worker's and the file's
PROGRESS_S = 60.0  # a part says how far it is once a minute

OK, HANDLED, UNHANDLED = OUTCOMES
_RAW = re.compile(r"\\x[0-9a-fA-F]{2}|\ufffd|\bb'|\bb\"")


# --------------------------------------------------------------------------- mutations


def mutate(data: bytes, rng: random.Random, max_ops: int = 3) -> bytes:
    """``data`` with one to ``max_ops`` random mutations."""
    buf = bytearray(data)
    for _ in range(rng.randint(1, max_ops)):
        op = rng.choice(_OPS)
        buf = op(buf, rng)
    return bytes(buf)


def _pos(buf: bytearray, rng: random.Random) -> int:
    return rng.randrange(len(buf) + 1) if buf else 0


def _span(rng: random.Random) -> int:
    return rng.choice((1, 1, 2, 4, 8, rng.randint(1, 64), rng.randint(1, 4096)))


def _random_bytes(rng: random.Random, n: int) -> bytes:
    kind = rng.randrange(4)
    if kind == 0:
        return rng.randbytes(n)
    if kind == 1:
        return bytes([rng.choice((0x00, 0xFF, 0x7F, 0x80))]) * n
    if kind == 2:  # a big little-endian length field
        val = rng.choice((0xFFFFFFFF, 0x7FFFFFFF, 0x80000000, 0xFFFFFFFFFFFFFFFF, 1 << 40, 0))
        return (val.to_bytes(8, "little") * (n // 8 + 1))[:n]
    return bytes(rng.choice(b"\n\r,;\t\"'#=:[]{}0123456789.-eE") for _ in range(n))


def _bit_flip(buf: bytearray, rng: random.Random) -> bytearray:
    if buf:
        for _ in range(rng.choice((1, 1, 2, 8))):
            i = rng.randrange(len(buf))
            buf[i] ^= 1 << rng.randrange(8)
    return buf


def _overwrite(buf: bytearray, rng: random.Random) -> bytearray:
    if buf:
        i = rng.randrange(len(buf))
        n = min(_span(rng), len(buf) - i)
        buf[i : i + n] = _random_bytes(rng, n)
    return buf


def _truncate(buf: bytearray, rng: random.Random) -> bytearray:
    return buf[: _pos(buf, rng)]


def _insert(buf: bytearray, rng: random.Random) -> bytearray:
    i = _pos(buf, rng)
    buf[i:i] = _random_bytes(rng, _span(rng))
    return buf


def _duplicate(buf: bytearray, rng: random.Random) -> bytearray:
    if buf:
        i = rng.randrange(len(buf))
        piece = buf[i : i + _span(rng)]
        j = _pos(buf, rng)
        buf[j:j] = piece
    return buf


def _delete(buf: bytearray, rng: random.Random) -> bytearray:
    if buf:
        i = rng.randrange(len(buf))
        del buf[i : i + _span(rng)]
    return buf


def mutate_json(doc: Any, rng: random.Random, max_ops: int = 3) -> Any:
    """``doc`` (parsed JSON) with one to ``max_ops`` values replaced, removed or added."""
    for _ in range(rng.randint(1, max_ops)):
        doc = _mutate_value(doc, rng, depth=0)
    return doc


def _json_value(rng: random.Random) -> Any:
    return rng.choice(
        (
            None,
            True,
            0,
            -1,
            2**63,
            -(2**63) - 1,
            10**30,
            1.5,
            float("1e308"),
            "",
            "WH",
            "x" * rng.choice((1, 100, 5000)),
            "123",
            "-0",
            [],
            {},
            [1, 2],
            {"a": 1},
            "\u0000",
            "../..",
        )
    )


def _mutate_value(v: Any, rng: random.Random, depth: int) -> Any:
    if isinstance(v, dict) and v and rng.random() < 0.8 and depth < 8:
        key = rng.choice(list(v))
        r = rng.random()
        if r < 0.15:
            del v[key]
        elif r < 0.25:
            v[rng.choice(("extra", key + "_", "format", "segments"))] = _json_value(rng)
        else:
            v[key] = _mutate_value(v[key], rng, depth + 1)
        return v
    if isinstance(v, list) and v and rng.random() < 0.8 and depth < 8:
        i = rng.randrange(len(v))
        r = rng.random()
        if r < 0.15:
            del v[i]
        elif r < 0.3:
            v.insert(i, v[i] if rng.random() < 0.5 else _json_value(rng))
        else:
            v[i] = _mutate_value(v[i], rng, depth + 1)
        return v
    return _json_value(rng)


_OPS = (_bit_flip, _bit_flip, _overwrite, _overwrite, _truncate, _insert, _duplicate, _delete)


# --------------------------------------------------------------------------- targets


@dataclass
class Seed:
    """One seed: a file, or a bag directory of which ``member`` (a file name) is mutated."""

    path: Path
    member: str | None = None

    @property
    def file(self) -> Path:
        return self.path / self.member if self.member else self.path


@dataclass
class Target:
    name: str
    read: Callable[[Path], Any]  # raises; its return value is "ok"
    handled: tuple[type[BaseException], ...]
    names_file: bool = True  # a handled message must name the file
    seeds: list[Seed] = field(default_factory=list)
    owner: str = "replay/readers"  # where fixes go (for the report)
    json: bool = False  # half the inputs mutate the parsed JSON, not the bytes
    #: the formats whose reader modules it runs (``fuzz_shards.FORMAT_MODULES``: its digest)
    formats: tuple[str, ...] = ()


def _read_log(path: Path) -> Any:
    from replay.readers import open_log

    errors = []
    for salvage in (False, True):
        try:
            open_log(path, salvage=salvage)
        except Exception as exc:
            errors.append(exc)
    # salvage must not fail where a strict read succeeded, and both must be clean otherwise
    for exc in errors:
        if not _is_handled(exc, (_log_read_error(),)):
            raise exc
    if errors:
        raise errors[-1]
    return None


def _log_read_error() -> type[Exception]:
    from replay.readers import LogReadError

    return LogReadError


def _is_handled(exc: BaseException, kinds: tuple[type[BaseException], ...]) -> bool:
    return isinstance(exc, kinds) and not isinstance(exc, MemoryError)


def _read_mapping(path: Path) -> Any:
    from replay.readers import load_mapping

    return load_mapping(path)


def _read_labels(path: Path) -> Any:
    from replay.labeling.store import LabelStore

    return LabelStore(path.parent.parent).load(path.parent.name, path.stem)


_LABEL_SPAN = (1_700_000_000_000_000_000, 1_700_000_060_000_000_000)


def _read_body(path: Path) -> Any:
    from replay.labeling.bodies import labels_doc, parse_json
    from replay.labeling.schema import DEFAULT_LABEL_SET, get_label_set

    body = parse_json(path.read_bytes())
    return labels_doc(body, "log", "anna", get_label_set(DEFAULT_LABEL_SET), *_LABEL_SPAN)


def targets(corpus: Path | None = None) -> dict[str, Target]:
    """Every target with its seeds; ``corpus`` is where the synthetic seeds are written."""
    from replay.labeling.bodies import BadBody

    lre = _log_read_error()
    corpus = corpus or Path(tempfile.mkdtemp(prefix="replay-fuzz-corpus-"))
    made = make_corpus(corpus)
    real = REALDATA

    def files(*globs: tuple[Path, str]) -> list[Seed]:
        out = []
        for base, pattern in globs:
            out += [Seed(p) for p in sorted(base.glob(pattern)) if p.is_file() and p.stat().st_size]
        return out

    def bags(storage: str, member: str | None) -> list[Seed]:
        dirs = sorted(d for d in (real / "ros2").glob("*") if d.is_dir()) if real.is_dir() else []
        dirs += [made[f"ros2-{storage}"]]
        out = []
        for d in dirs:
            meta = (d / "metadata.yaml").read_text(errors="replace")
            if f"storage_identifier: {storage}" not in meta:
                continue
            for f in sorted(d.iterdir()):
                if (member is None and f.name != "metadata.yaml") or f.name == member:
                    out.append(Seed(d, f.name))
        return out

    t = [
        Target(
            "mcap",
            _read_log,
            (lre,),
            seeds=files((FIXTURES, "*.mcap"), (FIXTURES, "reaching/*.mcap"), (real, "ros2/*/*.mcap"))
            + [Seed(made["mcap"])],
            owner="replay/readers/mcap.py",
            formats=("mcap",),
        ),
        Target(
            "ros1",
            _read_log,
            (lre,),
            seeds=files((real, "ros1/*.bag")) + [Seed(made["ros1"])],
            owner="replay/readers/rosbag1.py",
            formats=("ros1",),
        ),
        Target(
            "ros2-sqlite3",
            _read_log,
            (lre,),
            seeds=bags("sqlite3", None),
            owner="replay/readers/rosbag2.py",
            formats=("ros2",),
        ),
        Target(
            "ros2-mcap",
            _read_log,
            (lre,),
            seeds=bags("mcap", None),
            owner="replay/readers/rosbag2.py",
            formats=("ros2", "mcap"),
        ),
        Target(
            "metadata",
            _read_log,
            (lre,),
            seeds=bags("sqlite3", "metadata.yaml") + bags("mcap", "metadata.yaml"),
            owner="replay/readers/rosbag2.py",
            formats=("ros2", "mcap"),
        ),
        Target(
            "csv",
            _read_log,
            (lre,),
            seeds=files((FIXTURES, "*.csv")) + [Seed(made["csv"])],
            owner="replay/readers/tabular.py",
            formats=("table",),
        ),
        Target(
            "parquet",
            _read_log,
            (lre,),
            seeds=[Seed(made["parquet"])],
            owner="replay/readers/tabular.py",
            formats=("table",),
        ),
        Target(
            "mapping",
            _read_mapping,
            (lre,),
            seeds=files((FIXTURES, "*mapping*.toml")) + [Seed(made["mapping"])],
            owner="replay/readers/mapping_spec.py",
        ),
        Target(
            "labels",
            _read_labels,
            (ValueError,),
            seeds=[Seed(made["labels"])],
            owner="replay/labeling/store.py",
            json=True,
        ),
        Target(
            "bodies",
            _read_body,
            (BadBody,),
            names_file=False,
            seeds=[Seed(made["body"])],
            owner="replay/labeling/bodies.py",
            json=True,
        ),
    ]
    return {x.name: x for x in t}


BINARY = ("mcap", "ros1", "ros2-sqlite3", "ros2-mcap", "parquet")


def _write_csv(log: Any, path: Path) -> None:
    from replay.readers.tabular_write import write_csv

    write_csv(log, path)


def make_corpus(folder: Path) -> dict[str, Path]:
    """The seeds our own writers make, from a short synthetic log, into ``folder``."""
    from replay.labeling.store import LabelDoc, LabelStore
    from replay.log import Segment
    from replay.readers.writers import write_log, write_ros2

    from .synthetic import comanipulation_like

    folder.mkdir(parents=True, exist_ok=True)
    out = {
        "mcap": folder / "synthetic.mcap",
        "ros1": folder / "synthetic.bag",
        "ros2-mcap": folder / "synthetic_ros2_mcap",
        "ros2-sqlite3": folder / "synthetic_ros2_sqlite3",
        "parquet": folder / "synthetic.parquet",
        "csv": folder / "synthetic.csv",
        "mapping": folder / "mapping.toml",
        "labels": folder / "labels" / "log-1" / "anna.json",
        "body": folder / "body.json",
    }
    if all(p.exists() for p in out.values()):
        return out
    log = comanipulation_like(0.2, seed=3, wrench_hz=200.0, pose_hz=50.0, log_id="fuzz")
    writes = {
        "mcap": lambda p: write_log(log, p, "mcap"),
        "ros1": lambda p: write_log(log, p, "ros1"),
        "parquet": lambda p: write_log(log, p, "parquet"),
        "ros2-mcap": lambda p: write_ros2(log, p, storage="mcap"),
        "ros2-sqlite3": lambda p: write_ros2(log, p, storage="sqlite3"),
        "csv": lambda p: _write_csv(log, p),
    }
    for key, write in writes.items():
        if not out[key].exists():
            write(out[key])
    out["mapping"].write_text(
        'time = "log"\nclock_offset_s = 0.5\n\n[[stream]]\ntopic = "/ft"\nname = "human/wrench"\n'
        'field = "wrench"\nframe = "ft"\nscale = 1.0\n\n[[stream]]\ncolumns = ["Fx", "Fy", "Fz"]\n'
        'name = "robot/force"\nunits = ["N", "N", "N"]\n\n[table]\ntime_column = "time"\n'
        'time_unit = "ms"\n'
    )
    segs = (
        Segment(_LABEL_SPAN[0], _LABEL_SPAN[0] + 10**9, "WH", "anna", 0.9, "first"),
        Segment(_LABEL_SPAN[0] + 10**9, _LABEL_SPAN[0] + 3 * 10**9, "CD", "anna", None, ""),
    )
    if not out["labels"].exists():
        LabelStore(folder / "labels").save(LabelDoc("log-1", "anna", segs, 0, "comanipulation"))
    body = {
        "based_on_version": 2,
        "segments": [
            {
                "start_ns": str(_LABEL_SPAN[0]),
                "end_ns": _LABEL_SPAN[0] + 10**9,
                "label": "WH",
                "confidence": 0.5,
            },
            {
                "start_ns": _LABEL_SPAN[0] + 2 * 10**9,
                "end_ns": str(_LABEL_SPAN[0] + 3 * 10**9),
                "label": "CD",
                "note": "x",
                "suggested": True,
            },
        ],
    }
    out["body"].write_text(json.dumps(body))
    return out


# --------------------------------------------------------------------------- classifying


def classify(target: Target, path: Path, exc: BaseException | None) -> tuple[str, str]:
    """(outcome, why) for a read of ``path`` that raised ``exc`` (None: it succeeded)."""
    if exc is None:
        return OK, ""
    if not _is_handled(exc, target.handled):
        return UNHANDLED, f"{type(exc).__name__} is not the reader's error"
    msg = str(exc)
    if "\n" in msg or "\r" in msg:
        return UNHANDLED, "the message runs over several lines"
    if not msg.isprintable():
        return UNHANDLED, "the message has unprintable characters"
    if _RAW.search(msg):
        return UNHANDLED, "the message echoes raw bytes"
    if target.names_file and str(path) not in msg and path.name not in msg and path.parent.name not in msg:
        return UNHANDLED, "the message does not name the file"
    return HANDLED, ""


def _where(exc: BaseException) -> str:
    """The innermost frame in our package (or the innermost at all) that the exception passed."""
    frames = traceback.extract_tb(exc.__traceback__)
    ours = [f for f in frames if "/replay/" in f.filename and "/replay/testing/" not in f.filename]
    f = (ours or frames or [None])[-1]
    if f is None:
        return ""
    name = f.filename
    if str(ROOT) in name:
        name = os.path.relpath(name, ROOT)
    return f"{name}:{f.lineno} in {f.name}"


def _run_one(target_name: str, path: str, size: int, base_as: int) -> dict[str, Any]:
    """In the worker: read one input, capture stderr, classify."""
    target = _TARGETS[target_name]
    limit = base_as + HEADROOM + size
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    resource.setrlimit(resource.RLIMIT_AS, (min(limit, hard) if hard > 0 else limit, hard))
    err = tempfile.TemporaryFile()
    saved = os.dup(2)
    os.dup2(err.fileno(), 2)
    exc: BaseException | None = None
    try:
        target.read(Path(path))
    except BaseException as e:  # noqa: BLE001 - classifying everything is the point
        exc = e
    finally:
        sys.stderr.flush()
        os.dup2(saved, 2)
        os.close(saved)
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))
    err.seek(0)
    printed = err.read().decode("utf-8", "replace")
    outcome, why = classify(target, Path(path), exc)
    if outcome != UNHANDLED and ("Traceback" in printed or "Exception ignored" in printed):
        outcome, why = UNHANDLED, "a traceback was printed to stderr"
    res = {"outcome": outcome, "why": why}
    if exc is not None:
        res["exception"] = f"{type(exc).__name__}: {exc}"[:2000]
        res["where"] = _where(exc)
        if outcome == UNHANDLED:
            res["traceback"] = "".join(traceback.format_exception(exc))[-6000:]
    if printed.strip() and outcome == UNHANDLED:
        res["stderr"] = printed[-3000:]
    return res


_TARGETS: dict[str, Target] = {}


def _vm_size() -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmSize:"):
                return int(line.split()[1]) * 1024
    return 0


def _worker(conn, corpus: str) -> None:
    import warnings

    warnings.simplefilter("ignore")
    _TARGETS.update(targets(Path(corpus)))
    import replay.readers.mcap  # noqa: F401 - everything a read imports, before measuring
    import replay.readers.rosbag1  # noqa: F401
    import replay.readers.rosbag2  # noqa: F401
    import replay.readers.tabular  # noqa: F401

    base = _vm_size()
    conn.send("ready")
    while True:
        job = conn.recv()
        if job is None:
            return
        try:
            res = _run_one(*job, base)
        except BaseException as e:  # noqa: BLE001
            res = {"outcome": UNHANDLED, "why": "the harness failed", "exception": repr(e)}
        conn.send(res)


class Worker:
    """A process that reads inputs one at a time; killed and replaced on a hang or a crash."""

    def __init__(self, corpus: Path) -> None:
        self.corpus = corpus
        self.proc = None
        self.conn = None

    def _start(self) -> None:
        ctx = mp.get_context("fork") if sys.platform.startswith("linux") else mp.get_context()
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=_worker, args=(child, str(self.corpus)), daemon=True)
        self.proc.start()
        if not self.conn.poll(300) or self.conn.recv() != "ready":
            raise RuntimeError("the fuzz worker did not start")

    def run(
        self, target: str, path: Path, deadline: float = DEADLINE_S, retry_deadline: float | None = RETRY_S
    ) -> dict[str, Any]:
        """Read one input; its result. An input with no result within ``deadline`` is read once
        more, in a fresh worker, with ``retry_deadline`` (None: not again): a shared machine can
        stall a process for seconds, and only an input that hangs again is a hang."""
        if self.proc is None or not self.proc.is_alive():
            self._start()
        size = path.stat().st_size if path.is_file() else sum(f.stat().st_size for f in path.iterdir())
        self.conn.send((target, str(path), size))
        try:
            ready = self.conn.poll(deadline)
            res = self.conn.recv() if ready else None
        except (EOFError, OSError):
            res = {"outcome": UNHANDLED, "why": f"the worker died (exit code {self.proc.exitcode})"}
            self.stop()
            return res
        if res is None:
            self.stop()
            if retry_deadline is not None:
                again = self.run(target, path, retry_deadline, None)
                again["stalled_s"] = deadline  # no result within it the first time
                return again
            return {
                "outcome": UNHANDLED,
                "why": f"no result within {deadline:g} s (a hang)",
                "exception": "hang",
            }
        if res.get("exception", "").startswith("MemoryError"):
            self.stop()  # its heap may be in any state
        return res

    def stop(self) -> None:
        if self.proc is not None:
            self.proc.kill()
            self.proc.join()
            self.proc = None

    def __enter__(self) -> Worker:
        return self

    def __exit__(self, *exc) -> None:
        if self.proc is not None and self.proc.is_alive():
            try:
                self.conn.send(None)
                self.proc.join(5)
            except OSError:
                pass
        self.stop()


# --------------------------------------------------------------------------- campaigns


def make_input(target: Target, seed: int, index: int, into: Path) -> tuple[Path, Seed]:
    """Input ``index`` of the campaign ``seed`` for ``target``, written under ``into``."""
    rng = random.Random(f"{seed}:{target.name}:{index}")
    s = rng.choice(target.seeds)
    data = s.file.read_bytes()
    if target.json and rng.random() < 0.5:
        data = json.dumps(mutate_json(json.loads(data), rng)).encode()
    else:
        data = mutate(data, rng)
    if s.member:  # a bag directory: copy it, then damage one of its files
        dst = into / s.path.name
        if dst.exists():
            shutil.rmtree(dst)
        shutil.copytree(s.path, dst)
        (dst / s.member).write_bytes(data)
        return dst, s
    if target.name == "labels":  # the store's layout: <root>/<log id>/<annotator>.json
        dst = into / s.path.parent.name / s.path.name
        dst.parent.mkdir(parents=True, exist_ok=True)
    else:
        dst = into / s.path.name
    dst.write_bytes(data)
    return dst, s


def record(out: Path, target: Target, path: Path, res: dict[str, Any], provenance: dict) -> Path:
    """Copy an unhandled input and its ``.json`` into ``out/<target>/``; the name is its hash."""
    h = hashlib.sha1()
    files = sorted(path.iterdir()) if path.is_dir() else [path]
    for f in files:
        h.update(f.name.encode() + b"\0" + f.read_bytes())
    folder = out / target.name
    folder.mkdir(parents=True, exist_ok=True)
    stem = h.hexdigest()[:12]
    dst = folder / (f"{stem}-{path.name}" if path.is_file() else stem)
    if target.name == "labels":  # keep the store layout: <stem>/<log id>/<annotator>.json
        dst = folder / stem / path.parent.name / path.name
        dst.parent.mkdir(parents=True, exist_ok=True)
    if path.is_dir():
        if not dst.exists():
            shutil.copytree(path, dst)
    else:
        shutil.copyfile(path, dst)
    info = {"target": target.name, "input": dst.relative_to(folder).as_posix(), "owner": target.owner}
    info.update(
        {k: res[k] for k in ("outcome", "why", "exception", "where", "traceback", "stderr") if k in res}
    )
    info.update(provenance)
    (folder / f"{stem}.case.json").write_text(json.dumps(info, indent=1) + "\n")
    return dst


@dataclass
class Report:
    counts: dict[str, dict[str, int]] = field(default_factory=dict)
    seconds: dict[str, float] = field(default_factory=dict)
    unhandled: list[dict[str, Any]] = field(default_factory=list)
    #: per target, the input indices read, as [start, end) ranges (a time budget may stop a part early)
    ranges: dict[str, list[list[int]]] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        return {
            "counts": self.counts,
            "seconds": self.seconds,
            "ranges": self.ranges,
            "unhandled": self.unhandled,
        }

    def merge(self, other: Report) -> None:
        """Add a part's counts, ranges and unhandled inputs (its seconds: the longest part's)."""
        for name, counts in other.counts.items():
            mine = self.counts.setdefault(name, {OK: 0, HANDLED: 0, UNHANDLED: 0})
            for k, v in counts.items():
                mine[k] += v
        for name, secs in other.seconds.items():
            self.seconds[name] = max(self.seconds.get(name, 0.0), secs)
        for name, spans in other.ranges.items():
            self.ranges[name] = merge_ranges(self.ranges.get(name, []) + spans)
        self.unhandled += other.unhandled

    @classmethod
    def from_json(cls, doc: dict[str, Any]) -> Report:
        return cls(doc["counts"], doc["seconds"], doc["unhandled"], doc.get("ranges", {}))


def campaign(
    inputs: dict[str, int] | int,
    seed: int = 0,
    out: Path | None = None,
    names: Iterable[str] | None = None,
    start: int = 0,
    corpus: Path | None = None,
    progress: Callable[[str], None] | None = None,
    time_budget_s: float | None = None,
    per_signature: int = 3,
    jobs: int = 1,
) -> Report:
    """Read ``inputs`` mutated inputs per target (a dict: per target) and classify them.

    Unhandled inputs are recorded under ``out`` when it is given. ``time_budget_s`` stops
    each target early, sharing the budget evenly between the targets. Of the inputs that fail
    the same way (target, exception type, where), ``per_signature`` are recorded (per part).
    ``jobs`` > 1 splits each target's inputs into that many contiguous parts, read at once by
    as many processes (each with its own worker); the counts are the same as with one, since
    input ``i`` is the same bytes whoever reads it."""
    work = Path(tempfile.mkdtemp(prefix="replay-fuzz-"))
    corpus = corpus or work / "corpus"
    all_targets = targets(corpus)
    chosen = [all_targets[n] for n in (names or all_targets)]
    per_target_s = time_budget_s / len(chosen) if time_budget_s else None
    rep = Report()
    try:
        for t in chosen:
            n = inputs if isinstance(inputs, int) else inputs.get(t.name, 0)
            if jobs > 1 and n > 1:
                args = (jobs, out, corpus, per_target_s, per_signature, progress)
                part = _parallel(t, seed, start, n, *args)
            else:
                args = (out, corpus, work, per_target_s, per_signature, progress)
                part = _one_target(t, seed, start, n, *args)
            rep.merge(part)
            if progress:
                progress(f"{t.name}: {rep.counts[t.name]} in {rep.seconds[t.name]} s")
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return rep


def _one_target(
    t: Target,
    seed: int,
    start: int,
    n: int,
    out: Path | None,
    corpus: Path,
    work: Path,
    budget_s: float | None,
    per_signature: int,
    progress: Callable[[str], None] | None,
) -> Report:
    """Inputs ``start`` to ``start + n`` of ``t``, read by one worker."""
    rep = Report()
    seen: dict[tuple[str, str, str], int] = {}
    counts = {OK: 0, HANDLED: 0, UNHANDLED: 0}
    t0 = time.monotonic()
    end = start
    shown = t0
    with Worker(corpus) as w:
        for i in range(start, start + n):
            now = time.monotonic()
            if budget_s and now - t0 > budget_s:
                break
            if progress and now - shown >= PROGRESS_S:  # a long campaign says how far it is
                shown = now
                done = i - start
                rate = done / (now - t0)
                eta = (n - done) / rate if rate else float("inf")
                progress(
                    f"{t.name} {start:,}+: {done:,} of {n:,} read, {counts[UNHANDLED]} unhandled, "
                    f"{rate:.0f}/s, {eta / 60:.0f} min to go"
                )
            into = work / "in" / str(i % 2)
            if into.exists():
                shutil.rmtree(into)
            into.mkdir(parents=True)
            path, s = make_input(t, seed, i, into)
            res = w.run(t.name, path)
            counts[res["outcome"]] += 1
            if "stalled_s" in res and progress:
                progress(
                    f"{t.name} #{i}: no result within {res['stalled_s']:g} s; read again: {res['outcome']}"
                )
            end = i + 1
            if res["outcome"] == UNHANDLED:
                prov = {"seed": seed, "index": i, "from": str(s.file)}
                entry = {"target": t.name, **prov}
                entry.update({k: res.get(k, "") for k in ("why", "exception", "where")})
                sig = (t.name, res.get("exception", res["why"]).split(":")[0], res.get("where", ""))
                seen[sig] = seen.get(sig, 0) + 1
                if out is not None and seen[sig] <= per_signature:
                    entry["recorded"] = str(record(out, t, path, res, prov))
                rep.unhandled.append(entry)
                if progress and seen[sig] == 1:
                    what = res.get("exception", "")[:200]
                    progress(f"{t.name} #{i}: {res['why']}: {what} at {res.get('where', '')}")
    rep.counts[t.name] = counts
    rep.seconds[t.name] = round(time.monotonic() - t0, 2)
    rep.ranges[t.name] = merge_ranges([[start, end]])
    return rep


def _parallel(
    t: Target,
    seed: int,
    start: int,
    n: int,
    jobs: int,
    out: Path | None,
    corpus: Path,
    budget_s: float | None,
    per_signature: int,
    progress: Callable[[str], None] | None,
) -> Report:
    """``_one_target`` on ``jobs`` contiguous parts at once, each in a process of its own."""
    ctx = mp.get_context("fork") if sys.platform.startswith("linux") else mp.get_context()
    bounds = [start + n * k // jobs for k in range(jobs + 1)]
    parts = []
    for a, b in zip(bounds, bounds[1:], strict=False):
        if b > a:
            recv, send = ctx.Pipe(duplex=False)
            args = (t.name, seed, a, b - a, out, corpus, budget_s, per_signature, progress is not None, send)
            proc = ctx.Process(target=_part, args=args)  # not a daemon: it starts its own worker
            proc.start()
            send.close()
            parts.append((proc, recv))
    rep = Report()
    for proc, recv in parts:
        try:
            doc = recv.recv()
        except EOFError:
            proc.join()
            raise RuntimeError(f"a fuzz part of {t.name} died (exit code {proc.exitcode})") from None
        proc.join()
        rep.merge(Report.from_json(doc))
    return rep


def _part(name, seed, start, n, out, corpus, budget_s, per_signature, talk, conn) -> None:
    work = Path(tempfile.mkdtemp(prefix="replay-fuzz-part-"))
    try:
        t = targets(corpus)[name]
        say = (lambda s: print(s, flush=True)) if talk else None
        rep = _one_target(t, seed, start, n, out, corpus, work, budget_s, per_signature, say)
        conn.send(rep.to_json())
    finally:
        conn.close()
        shutil.rmtree(work, ignore_errors=True)


def replay_input(target_name: str, path: Path, deadline: float = 60.0) -> dict[str, Any]:
    """Read one recorded input the way the campaign does (a worker, a deadline); its result."""
    corpus = Path(tempfile.mkdtemp(prefix="replay-fuzz-corpus-"))
    try:
        with Worker(corpus) as w:
            return w.run(target_name, path, deadline)
    finally:
        shutil.rmtree(corpus, ignore_errors=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m replay.testing.fuzz", description=__doc__.split("\n\n")[0])
    ap.add_argument("--inputs", type=int, default=1_000_000, help="inputs per target (default 10^6)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--start", type=int, default=0, help="index of the first input (to resume)")
    ap.add_argument("--out", type=Path, default=ROOT / "tests" / "readers" / "fuzz_regressions")
    ap.add_argument("--targets", default="", help="comma-separated (default: all): " + ", ".join(_NAMES))
    ap.add_argument("--minutes", type=float, default=None, help="stop after this long in all")
    ap.add_argument("--json", type=Path, default=None, help="write the counts here")
    ap.add_argument("--jobs", type=int, default=1, help="processes reading at once (default 1)")
    args = ap.parse_args(argv)
    names = parse_targets(ap, args.targets)
    t0 = time.monotonic()
    rep = campaign(
        args.inputs,
        args.seed,
        args.out,
        names,
        args.start,
        progress=lambda s: print(s, flush=True),
        time_budget_s=args.minutes * 60 if args.minutes else None,
        jobs=args.jobs,
    )
    command = " ".join(["python -m replay.testing.fuzz", *(argv if argv is not None else sys.argv[1:])])
    doc = {"command": command, **rep.to_json()}
    doc["total_seconds"] = round(time.monotonic() - t0, 1)
    if args.json:
        args.json.write_text(json.dumps(doc, indent=1) + "\n")
    total = sum(c[UNHANDLED] for c in rep.counts.values())
    print(f"{total} unhandled of {sum(sum(c.values()) for c in rep.counts.values())} inputs")
    return 1 if total else 0


def parse_targets(ap: argparse.ArgumentParser, text: str) -> list[str]:
    """``--targets``: comma-separated names (empty: all); an unknown one is a usage error."""
    names = [n for n in text.split(",") if n] or list(_NAMES)
    unknown = [n for n in names if n not in _NAMES]
    if unknown:
        ap.error(f"unknown target {unknown[0]!r}; the targets are {', '.join(_NAMES)}")
    return names


_NAMES = (
    *("mcap", "ros1", "ros2-sqlite3", "ros2-mcap", "metadata"),
    *("csv", "parquet", "mapping", "labels", "bodies"),
)

if __name__ == "__main__":
    sys.exit(main())
