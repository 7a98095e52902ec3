"""ROS2 bag directories: ``metadata.yaml`` plus sqlite3 or MCAP storage files.

``metadata.yaml`` versions 4 to 9 are read; the storage files it lists are read in its
order (a split bag is one log). MCAP storage goes through our MCAP reader; sqlite3
storage through the standard library's sqlite3, messages in recorded order. Connection
ids are the topic's place in the metadata, the same whichever file a message sits in.
Definitions come from the storage (MCAP schemas, the sqlite ``message_definitions``
table of newer bags), else from rosbags' typestores.
"""

from __future__ import annotations

import sqlite3
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from .errors import Damaged, LogReadError
from .mcap import read_mcap
from .raw import Connection, RawBatch, RawLog, holdable
from .typestores import TypeCollector

SUPPORTED_VERSIONS = range(1, 10)
SERIALISATIONS = {"cdr": "cdr"}
_ROWS = 65536  # sqlite rows fetched at a time


# libyaml's parser (PyYAML's C binding) reads a bag's metadata about 15 times faster than the
# pure-Python one, which took 13 ms of a 17 ms open of a small bag; the same documents, the same
# errors (MarkedYAMLError with a problem and a mark)
_YAML_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def _yaml_problem(exc: yaml.YAMLError) -> str:
    """A YAML error as one line: what is wrong and where (PyYAML's own text spans lines)."""
    mark = getattr(exc, "problem_mark", None)
    problem = getattr(exc, "problem", None) or getattr(exc, "context", None) or "cannot be parsed"
    where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
    return f"not valid YAML: {problem}{where}"


def _metadata(path: Path) -> dict[str, Any]:
    meta_path = path / "metadata.yaml"
    if not meta_path.is_file():
        raise LogReadError(path, "", "a ROS2 bag directory needs metadata.yaml, and this one has none")
    try:
        data = meta_path.read_bytes()
    except OSError as exc:
        raise LogReadError(meta_path, "", f"cannot be read: {exc.strerror or exc}") from None
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise LogReadError(
            meta_path, f"byte {exc.start}", "not UTF-8 text (a damaged metadata file?)"
        ) from None
    try:
        doc = yaml.load(text, Loader=_YAML_LOADER)
    except yaml.YAMLError as exc:
        raise LogReadError(meta_path, "", _yaml_problem(exc)) from None
    except (RecursionError, ValueError, TypeError, OverflowError) as exc:  # e.g. a huge or odd scalar
        raise LogReadError(meta_path, "", f"not valid YAML: {type(exc).__name__}") from None
    info = doc.get("rosbag2_bagfile_information") if isinstance(doc, dict) else None
    if not isinstance(info, dict):
        raise LogReadError(
            meta_path, "", "not a rosbag2 metadata file: no rosbag2_bagfile_information mapping"
        )
    version = info.get("version")
    if isinstance(version, bool) or version not in SUPPORTED_VERSIONS:
        raise LogReadError(
            meta_path, "version", f"metadata version {_short(version)} is not supported (1 to 9 are)"
        )
    return info


def _size(f: Path) -> int:
    try:
        return f.stat().st_size
    except OSError:
        return 0


def _short(value: Any, limit: int = 60) -> str:
    """A value from the metadata, quoted for a message and cut short."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _topic(entry: Any, i: int, meta_path: Path) -> tuple[str, str, str, int]:
    """(name, type, serialisation format, message count) of ``topics_with_message_count[i]``."""
    where = f"topics_with_message_count[{i}]"
    tm = entry.get("topic_metadata") if isinstance(entry, dict) else None
    if not isinstance(tm, dict):
        raise LogReadError(meta_path, where, "has no topic_metadata mapping")
    for key in ("name", "type"):
        if not isinstance(tm.get(key), str):
            raise LogReadError(meta_path, f"{where}.topic_metadata.{key}", "missing, or not a string")
    fmt = tm.get("serialization_format", "")
    count = entry.get("message_count", 0)
    if isinstance(count, bool) or not isinstance(count, int) or count < 0:
        raise LogReadError(meta_path, f"{where}.message_count", f"not a count: {_short(count)}")
    return tm["name"], tm["type"], fmt if isinstance(fmt, str) else repr(fmt), count


def _list(info: dict, key: str, meta_path: Path) -> list:
    value = info.get(key) or []
    if not isinstance(value, list):
        raise LogReadError(meta_path, key, f"must be a list, not {type(value).__name__}")
    return value


def read_rosbag2(path: str | Path, salvage: bool = False) -> RawLog:
    """Open a ROS2 bag directory (or its ``metadata.yaml``)."""
    p = Path(path)
    if p.is_file() and p.name == "metadata.yaml":
        p = p.parent
    if not p.exists():
        raise LogReadError(p, "", "no such file or directory")
    info = _metadata(p)
    meta_path = p / "metadata.yaml"
    storage = info.get("storage_identifier", "")
    if storage not in ("sqlite3", "mcap"):
        raise LogReadError(meta_path, "storage_identifier", f"storage {_short(storage)} is not supported")
    if info.get("compression_format") or info.get("compression_mode"):
        raise LogReadError(
            meta_path,
            "compression_format",
            f"compressed bags ({_short(info.get('compression_format'))}) are not supported",
        )
    warnings: list[str] = []
    connections: dict[int, Connection] = {}
    counts: dict[int, int] = {}
    for i, entry in enumerate(_list(info, "topics_with_message_count", meta_path)):
        name, msgtype, fmt, count = _topic(entry, i, meta_path)
        if fmt not in SERIALISATIONS:
            problem = f"topic {name} has serialisation format {_short(fmt)}, which is not supported (cdr is)"
            if not salvage:
                raise LogReadError(meta_path, f"topics_with_message_count[{i}]", problem)
            warnings.append(f"{problem}; its messages are counted, not decoded")
        connections[i] = Connection(i, name, msgtype, SERIALISATIONS.get(fmt, ""))
        counts[i] = count
    files = []
    for i, f in enumerate(_list(info, "relative_file_paths", meta_path)):
        if not isinstance(f, str) or not f or "\x00" in f:
            raise LogReadError(meta_path, f"relative_file_paths[{i}]", f"not a file name: {_short(f)}")
        files.append(p / f)
    for f in files:
        try:
            present = f.is_file()
        except (OSError, ValueError):  # a name too long for the file system, say
            present = False
        if not present:
            raise LogReadError(f, "", "a storage file listed in metadata.yaml is missing")
    types = TypeCollector(ros1=False)
    raw = RawLog(str(p), f"ros2-{storage}", connections, types.store, iter(()), warnings, {}, counts)
    # the bag is read whole: metadata.yaml's counts size the arrays, if its files can hold them
    raw.expected_counts = holdable(counts, sum(_size(f) for f in files))
    by_topic = {c.topic: c.id for c in connections.values()}
    if isinstance(info.get("custom_data"), dict):
        raw.metadata["custom_data"] = dict(info["custom_data"])
    reader = _mcap_batches if storage == "mcap" else _sqlite_batches

    def run() -> Iterator[RawBatch]:
        try:
            for f in files:
                yield from reader(f, by_topic, types, raw, salvage)
        except Damaged as exc:
            if not salvage:
                raise LogReadError(p, exc.place, exc.problem) from None
            warnings.append(f"{exc.place}: {exc.problem}; dropped everything from there on")
        warnings.extend(w for w in types.warnings if w not in warnings)

    raw.batches = run()
    # definitions may arrive with the first storage file; complete with rosbags' store now for
    # sqlite bags without a definitions table, and again as MCAP files declare theirs
    raw.typestore = types.finish({c.msgtype for c in connections.values()})
    return raw


def _mcap_batches(f: Path, by_topic, types: TypeCollector, raw: RawLog, salvage: bool) -> Iterator[RawBatch]:
    inner = read_mcap(f, salvage=salvage)
    for batch in inner.batches:
        conn = inner.connections[batch.conn]
        if conn.topic not in by_topic:
            raw.warnings.append(f"{f.name}: topic {conn.topic} is not in metadata.yaml; skipped")
            by_topic[conn.topic] = None
        cid = by_topic[conn.topic]
        if cid is None:
            continue
        for name, defs in inner.typestore.fielddefs.items():
            if name not in types.store.fielddefs:
                types.store.register({name: defs})
        raw.typestore = types.store
        batch.conn = cid
        yield batch
    raw.warnings.extend(f"{f.name}: {w}" for w in inner.warnings)


def _sqlite_batches(
    f: Path, by_topic, types: TypeCollector, raw: RawLog, salvage: bool
) -> Iterator[RawBatch]:
    """The messages of one sqlite3 storage file, in timestamp order.

    Any sqlite3 error (a damaged page, a table or column missing, a row of the wrong types) is
    ``Damaged`` at the place it was met: when salvaging, the rows read before it are kept."""
    place = f.name
    try:
        db = sqlite3.connect(f"file:{f}?mode=ro&immutable=1", uri=True)
    except _SQL_ERRORS as exc:
        raise Damaged(place, f"not a readable sqlite3 database: {_sql_problem(exc)}") from None
    db.text_factory = _text  # damaged text in a row must not raise UnicodeDecodeError
    try:
        try:
            tables = {r[0] for r in db.execute("SELECT name FROM sqlite_master WHERE type='table'")}
            for need in ("topics", "messages"):
                if need not in tables:
                    raise Damaged(place, f"no {need} table: not the storage of a ROS2 bag")
            if "message_definitions" in tables:
                place = f"{f.name}, table message_definitions"
                for typ, enc, text in db.execute(
                    "SELECT topic_type, encoding, encoded_message_definition FROM message_definitions"
                ):
                    if isinstance(typ, str) and isinstance(text, str):
                        types.add_msgdef(typ, text, fmt="idl" if enc == "ros2idl" else "msg")
                raw.typestore = types.finish({c.msgtype for c in raw.connections.values()})
            place = f"{f.name}, table topics"
            topic_ids = {}
            for tid, name in db.execute("SELECT id, name FROM topics"):
                if isinstance(name, str):
                    topic_ids[tid] = by_topic.get(name)
            place = f"{f.name}, table messages"
            cur = db.execute("SELECT topic_id, timestamp, data FROM messages ORDER BY timestamp, id")
        except _SQL_ERRORS as exc:
            if salvage and place == f"{f.name}, table messages":  # what sqlite can still read, row by row
                yield from _salvage_messages(db, f, topic_ids, raw, 0, _sql_problem(exc))
                return
            raise Damaged(place, f"not a readable sqlite3 database: {_sql_problem(exc)}") from None
        row_no = 0
        while True:
            try:
                rows = cur.fetchmany(_ROWS)
            except _SQL_ERRORS as exc:
                if salvage:  # the rows in order so far were read; the rest, row by row
                    yield from _salvage_messages(db, f, topic_ids, raw, row_no, _sql_problem(exc))
                    return
                problem = f"sqlite3 error: {_sql_problem(exc)}"
                raise Damaged(f"{f.name}, after message row {row_no}", problem) from None
            if not rows:
                break
            groups: dict[int, tuple[list[int], list[bytes]]] = {}
            for k, (tid, ts, data) in enumerate(rows):
                cid = topic_ids.get(tid)
                if cid is None:
                    continue
                if not isinstance(ts, int) or not isinstance(data, bytes) or not -(2**63) <= ts < 2**63:
                    yield from _groups(groups)
                    raise Damaged(
                        f"{f.name}, message row {row_no + k + 1}",
                        "its timestamp is not an int64 or its data not a blob",
                    )
                g = groups.setdefault(cid, ([], []))
                g[0].append(ts)
                g[1].append(data)
            row_no += len(rows)
            yield from _groups(groups)
    finally:
        db.close()


#: sqlite3 raises UnicodeDecodeError where its own message (a damaged schema, quoted) is not
#: UTF-8, and MemoryError where sqlite reports SQLITE_NOMEM: a damaged record can make sqlite fail
#: to allocate a value for one row (seen at 13 MiB resident), and the next query may read fine
_SQL_ERRORS = (sqlite3.Error, UnicodeDecodeError, MemoryError)


def _sql_problem(exc: Exception) -> str:
    if isinstance(exc, UnicodeDecodeError):
        return "its schema is damaged (sqlite's message about it is not even text)"
    if isinstance(exc, MemoryError):
        return "sqlite ran out of memory reading a row (a damaged record can ask for more than there is)"
    return str(exc)


def _text(data: bytes) -> str:
    return data.decode("utf-8", "replace")


def _groups(groups: dict[int, tuple[list[int], list[bytes]]]) -> Iterator[RawBatch]:
    for cid, (ts, data) in groups.items():
        yield RawBatch.from_payloads(cid, np.asarray(ts, dtype=np.int64), data)
    groups.clear()


_SALVAGE_QUERIES = 200_000  # at most this many queries narrow down the unreadable ids


def _query_budget(f: Path) -> int:
    """How many id-range queries the salvage of ``f`` may spend.

    Narrowing down unreadable ids costs about two queries per id. A row needs at least its
    2-byte cell pointer on a leaf page, so a file of n bytes holds fewer than n / 2 rows, and
    ids written from 1 up (as ROS2 writes them) lie below that: a budget of n + 256 queries
    follows every one of them, where a table's root page is unreadable too, without spending
    ``_SALVAGE_QUERIES`` on ids that cannot be there. Ranges still waiting when it is spent
    are each tried once, whole."""
    return min(_SALVAGE_QUERIES, _size(f) + 256)


def _salvage_messages(
    db: sqlite3.Connection, f: Path, topic_ids: dict, raw: RawLog, done: int, error: str
) -> Iterator[RawBatch]:
    """Salvage: the message rows of a damaged sqlite3 file that can still be read.

    Rows are read by ranges of ids; a range that fails is halved until the failing ids are
    single rows (or the query budget, ``_query_budget``, is spent), which are skipped. The rows
    read are put in the order of the normal read (timestamp, id); its first ``done`` rows were
    already handed on by it (they come before the first unreadable row in that order), so they
    are skipped.
    """
    try:
        lo, hi = db.execute("SELECT min(id), max(id) FROM messages").fetchone()
        bounds = "known"
    except _SQL_ERRORS:
        lo, hi, bounds = 1, 2**62, "unknown"
    if not isinstance(lo, int) or not isinstance(hi, int):
        lo, hi = 1, 0
    rows: list[tuple[int, int, int, bytes]] = []
    lost: list[tuple[int, int]] = []
    todo = [(lo, hi)]  # a range that fails is halved; one that reads is read whole
    queries, budget = 0, _query_budget(f)
    while todo:
        a, b = todo.pop()
        queries += 1
        try:
            got = db.execute(
                "SELECT timestamp, id, topic_id, data FROM messages WHERE id BETWEEN ? AND ?", (a, b)
            ).fetchall()
        except _SQL_ERRORS:
            if a == b or queries >= budget:
                lost.append((a, b))
            else:
                m = (a + b) // 2
                todo += [(m + 1, b), (a, m)]
            continue
        rows += [
            r for r in got if isinstance(r[0], int) and -(2**63) <= r[0] < 2**63 and isinstance(r[3], bytes)
        ]
    rows.sort(key=lambda r: (r[0], r[1]))
    kept = rows[done:]
    merged = _merge(lost)
    spans = ", ".join(f"{a}" if a == b else f"{a}-{b}" for a, b in merged[:5])
    more = " and more" if len(merged) > 5 else ""
    n_lost = sum(b - a + 1 for a, b in lost) if bounds == "known" else None
    lost_text = f"{n_lost} rows lost" if n_lost is not None else "an unknown number of rows lost"
    raw.warnings.append(
        f"{f.name}, table messages: sqlite3 error: {error}; read the rows sqlite can still read one id"
        f" range at a time: kept {len(rows)} rows, {lost_text}" + (f" (ids {spans}{more})" if lost else "")
    )
    groups: dict[int, tuple[list[int], list[bytes]]] = {}
    for ts, _id, tid, data in kept:
        cid = topic_ids.get(tid)
        if cid is None:
            continue
        g = groups.setdefault(cid, ([], []))
        g[0].append(ts)
        g[1].append(data)
        if len(g[0]) >= _ROWS:
            yield from _groups(groups)
    yield from _groups(groups)


def _merge(spans: list[tuple[int, int]]) -> list[tuple[int, int]]:
    out: list[tuple[int, int]] = []
    for a, b in sorted(spans):
        if out and a <= out[-1][1] + 1:
            out[-1] = (out[-1][0], max(out[-1][1], b))
        else:
            out.append((a, b))
    return out
