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
from .raw import Connection, RawBatch, RawLog
from .typestores import TypeCollector

SUPPORTED_VERSIONS = range(1, 10)
SERIALISATIONS = {"cdr": "cdr"}
_ROWS = 65536  # sqlite rows fetched at a time


def _metadata(path: Path) -> dict[str, Any]:
    meta_path = path / "metadata.yaml"
    if not meta_path.is_file():
        raise LogReadError(path, "", "a ROS2 bag directory needs metadata.yaml, and this one has none")
    try:
        doc = yaml.safe_load(meta_path.read_text(encoding="utf-8"))
        info = doc["rosbag2_bagfile_information"]
    except (yaml.YAMLError, KeyError, TypeError) as exc:
        raise LogReadError(meta_path, "", f"not a rosbag2 metadata file: {exc}") from None
    version = info.get("version")
    if version not in SUPPORTED_VERSIONS:
        raise LogReadError(
            meta_path, "version", f"metadata version {version!r} is not supported (1 to 9 are)"
        )
    return info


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
        raise LogReadError(meta_path, "storage_identifier", f"storage {storage!r} is not supported")
    if info.get("compression_format") or info.get("compression_mode"):
        raise LogReadError(
            meta_path,
            "compression_format",
            f"compressed bags ({info.get('compression_format')}) are not supported",
        )
    warnings: list[str] = []
    connections: dict[int, Connection] = {}
    counts: dict[int, int] = {}
    for i, entry in enumerate(info.get("topics_with_message_count") or []):
        tm = entry["topic_metadata"]
        fmt = tm.get("serialization_format", "")
        if fmt not in SERIALISATIONS:
            problem = f"topic {tm['name']} has serialisation format {fmt!r}, which is not supported (cdr is)"
            if not salvage:
                raise LogReadError(meta_path, f"topics_with_message_count[{i}]", problem)
            warnings.append(f"{problem}; its messages are counted, not decoded")
        connections[i] = Connection(i, tm["name"], tm["type"], SERIALISATIONS.get(fmt, ""))
        counts[i] = int(entry.get("message_count", 0))
    files = [p / f for f in info.get("relative_file_paths") or []]
    for f in files:
        if not f.is_file():
            raise LogReadError(f, "", "a storage file listed in metadata.yaml is missing")
    types = TypeCollector(ros1=False)
    raw = RawLog(str(p), f"ros2-{storage}", connections, types.store, iter(()), warnings, {}, counts)
    by_topic = {c.topic: c.id for c in connections.values()}
    if info.get("custom_data"):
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
    try:
        db = sqlite3.connect(f"file:{f}?mode=ro&immutable=1", uri=True)
        tables = {r[0] for r in db.execute("SELECT name FROM sqlite_master WHERE type='table'")}
    except sqlite3.DatabaseError as exc:
        raise Damaged(f"{f.name}", f"not a readable sqlite3 database: {exc}") from None
    try:
        if "message_definitions" in tables:
            for typ, enc, text in db.execute(
                "SELECT topic_type, encoding, encoded_message_definition FROM message_definitions"
            ):
                types.add_msgdef(typ, text, fmt="idl" if enc == "ros2idl" else "msg")
            raw.typestore = types.finish({c.msgtype for c in raw.connections.values()})
        topic_ids = {}
        for tid, name in db.execute("SELECT id, name FROM topics"):
            topic_ids[tid] = by_topic.get(name)
        cur = db.execute("SELECT topic_id, timestamp, data FROM messages ORDER BY timestamp, id")
        row_no = 0
        while True:
            try:
                rows = cur.fetchmany(_ROWS)
            except sqlite3.DatabaseError as exc:
                raise Damaged(f"{f.name}, after message row {row_no}", f"sqlite3 error: {exc}") from None
            if not rows:
                break
            row_no += len(rows)
            groups: dict[int, tuple[list[int], list[bytes]]] = {}
            for tid, ts, data in rows:
                cid = topic_ids.get(tid)
                if cid is not None:
                    g = groups.setdefault(cid, ([], []))
                    g[0].append(ts)
                    g[1].append(data)
            for cid, (ts, data) in groups.items():
                yield RawBatch.from_payloads(cid, np.asarray(ts, dtype=np.int64), data)
    finally:
        db.close()
