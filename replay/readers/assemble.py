"""Raw batches -> canonical ``Log``: decoding, mapping, ordering and checks.

The container readers hand over batches in file order. Here each batch is decoded (in
bulk where the type allows, else message by message with rosbags), mapped to canonical
columns, and collected per stream; at the end every stream is put in log-time order
(stable, so messages received at the same instant keep their recorded order) and its
timestamps are checked. Irregular stamps are reported in ``Log.warnings``,
never re-ordered or dropped.

Where the container states how many messages each topic will bring (``RawLog.expected_counts``),
a stream's arrays are made at that size on its first batch and filled in place (``_Series``):
a whole read then holds about one copy of its streams, not their pieces and a concatenation.
"""

from __future__ import annotations

import json
import struct
from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np
from rosbags.serde import SerdeError

from ..log import Event, Log, Segment, Stream
from . import mapping as m
from .columnar import PayloadError, Ragged, StringColumn, decode_columns
from .errors import Damaged
from .generic import flatten_messages
from .label_topic import LABEL_TOPIC, LabelMessages
from .mapping_spec import MappingSpec, StreamRule
from .raw import Connection, RawBatch, RawLog

#: what decoding a damaged payload raises (rosbags' deserialisers, numpy, json): the payload is
#: then ``Damaged``, never a crash of the reader
_UNDECODABLE = (
    SerdeError,
    ValueError,
    IndexError,
    KeyError,
    AssertionError,
    TypeError,
    OverflowError,
    struct.error,
    RecursionError,
)

#: The topic our writers use for what ROS messages cannot carry (stream names, units, events...).
META_TOPIC = "/hrc_replay/log"


@dataclass
class _Piece:
    log_time: np.ndarray
    stamp: np.ndarray | None
    values: np.ndarray


class _Series:
    """One output stream's log times, header stamps and values, as the batches bring them.

    When the container says beforehand how many messages will come (an MCAP file's statistics,
    read whole), the arrays are made at that size once and every batch is copied into place: the
    read then holds one copy of each stream, not its pieces and their concatenation. Without a
    count, or when more come than it said, the batches are kept as pieces and joined at the end.
    """

    def __init__(self, width: int, capacity: int, stamps: bool) -> None:
        self.stamps = stamps  # header stamps are wanted (the time source is ``header``)
        self.n = 0
        self.pieces: list[_Piece] = []
        self.log_time: np.ndarray | None = None
        self.stamp: np.ndarray | None = None
        self.values: np.ndarray | None = None
        if capacity > 0:
            self.log_time = np.empty(capacity, dtype=np.int64)
            self.values = np.empty((capacity, width), dtype=np.float64)
            self.stamp = np.empty(capacity, dtype=np.int64) if stamps else None

    def add(self, log_time: np.ndarray, stamp: np.ndarray | None, values) -> None:
        """One batch: ``values`` is an (N, C) array, or the C columns as (N,) arrays."""
        if stamp is None:
            self.stamps = False  # one batch without stamps: the stream is timed by log time
            self.stamp = None
        k = int(log_time.shape[0])
        if self.values is not None and self.n + k <= self.values.shape[0]:
            lo, hi = self.n, self.n + k
            self.log_time[lo:hi] = log_time
            if self.stamp is not None:
                self.stamp[lo:hi] = stamp
            if not isinstance(values, np.ndarray):
                values = _side_by_side(values)
            if isinstance(values, np.ndarray):
                self.values[lo:hi] = values
            else:
                for j, col in enumerate(values):
                    self.values[lo:hi, j] = col
            self.n = hi
            return
        if self.values is not None:  # more messages than the count said: pieces from here on
            self._spill()
        if not isinstance(values, np.ndarray):
            values = np.stack([np.asarray(c, dtype=np.float64) for c in values], axis=1)
        self.pieces.append(_Piece(log_time, stamp if self.stamps else None, values))

    def _spill(self) -> None:
        n = self.n
        stamp = self.stamp[:n] if self.stamp is not None else None
        self.pieces.append(_Piece(self.log_time[:n], stamp, self.values[:n]))
        self.log_time = self.stamp = self.values = None

    def take(self) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
        """(log times, header stamps or None, values), every batch in arrival order; the series
        lets go of them."""
        if self.values is not None and not self.pieces:
            n, cap = self.n, self.values.shape[0]
            log_time, stamp, values = self.log_time, self.stamp, self.values
            if n < cap:  # fewer than the count said (salvage): copies, so the rest is freed
                log_time, values = log_time[:n].copy(), values[:n].copy()
                stamp = stamp[:n].copy() if stamp is not None else None
        else:
            if self.values is not None:
                self._spill()
            log_time = np.concatenate([p.log_time for p in self.pieces])
            values = np.concatenate([p.values for p in self.pieces])
            stamp = np.concatenate([p.stamp for p in self.pieces]) if self.stamps else None
        self.pieces = []
        self.log_time = self.stamp = self.values = None
        return log_time, stamp if self.stamps else None, values


def _side_by_side(cols: list) -> np.ndarray | list:
    """The (N,) float64 columns as one (N, C) strided view where each lies 8 bytes after the one
    before, with one stride (consecutive float64 fields of one record, from the fixed-layout
    decoder: a wrench's six, a pose's seven): copied as one block. Otherwise ``cols`` unchanged.

    The view addresses exactly the columns' own elements, so its values are theirs."""
    first = cols[0] if cols else None
    if not isinstance(first, np.ndarray) or first.ndim != 1 or first.dtype != np.float64:
        return cols
    step, at = first.strides[0], first.__array_interface__["data"][0]
    for j, col in enumerate(cols):
        if (
            not isinstance(col, np.ndarray)
            or col.dtype != np.float64
            or col.shape != first.shape
            or col.strides != (step,)
            or col.__array_interface__["data"][0] != at + 8 * j
        ):
            return cols
    return np.lib.stride_tricks.as_strided(first, (first.shape[0], len(cols)), (step, 8), writeable=False)


@dataclass
class _Acc:
    """Everything collected for one output stream."""

    topic: str
    columns: tuple[str, ...]
    units: tuple[str, ...]
    frame: str
    rule: StreamRule | None
    series: _Series


@dataclass
class TopicInfo:
    topic: str
    msgtype: str
    count: int = 0
    streams: set[str] = field(default_factory=set)


class Assembler:
    """Collects decoded batches of one log; ``finish()`` gives the ``Log``."""

    def __init__(self, raw: RawLog, mapping: MappingSpec | None = None, salvage: bool = False) -> None:
        self.raw = raw
        #: salvaging: a message that does not decode as its type is dropped alone, with a warning;
        #: otherwise ``add`` raises ``Damaged`` and the reader reports the file as damaged
        self.salvage = salvage
        self.spec = mapping or MappingSpec()
        self.accs: dict[str, _Acc] = {}
        self.topics: dict[str, TopicInfo] = {}
        self.events: list[Event] = []
        self.meta_payloads: list[dict] = []
        self.labels = LabelMessages()  # the /hrc_replay/labels channel (see label_topic)
        #: messages per topic that the batches will bring, where the container knows (see ``_acc``)
        self.expected: dict[str, int] = {}
        for cid, count in raw.expected_counts.items():
            conn = raw.connections.get(cid)
            if conn is not None:
                self.expected[conn.topic] = self.expected.get(conn.topic, 0) + int(count)
        self.warnings: list[str] = []  # the reader's own (raw.warnings) come first in the result
        self._warned: set[str] = set()
        self._wants: dict[tuple[str, str], object] = {}  # (type, mapping field) -> decode_columns' want
        self._plans: dict = {}  # decode_columns' fixed layouts, for this read's batches

    def warn_once(self, key: str, text: str) -> None:
        if key not in self._warned:
            self._warned.add(key)
            self.warnings.append(text)

    # -- decoding ---------------------------------------------------------------------
    def add(self, batch: RawBatch) -> None:
        conn = self.raw.connections[batch.conn]
        info = self.topics.setdefault(conn.topic, TopicInfo(conn.topic, conn.msgtype))
        info.count += len(batch)
        if not len(batch):
            return
        if conn.topic == META_TOPIC:
            self._add_meta(conn, batch)
            return
        if conn.topic == LABEL_TOPIC:
            self.labels.add(batch)
            return
        rule = self.spec.rule_for_topic(conn.topic)
        try:
            cols = self._decode(conn, batch, rule)
        except Damaged as exc:
            if not self.salvage:
                raise
            batch = self._decodable(conn, batch, rule, exc)
            cols = self._decode(conn, batch, rule) if len(batch) else None
        if cols is None:
            return
        name = rule.name if rule else conn.topic.lstrip("/") or conn.topic
        if conn.msgtype in m.TF_TYPES:
            self._add_tf(conn, batch, cols, rule, info)
        elif conn.msgtype == m.JOINT_STATE and not (rule and rule.field):
            self._add_joints(conn, batch, cols, rule, name, info)
        else:
            self._add_plain(conn, batch, cols, rule, name, info)

    def _decodable(
        self, conn: Connection, batch: RawBatch, rule: StreamRule | None, exc: Damaged
    ) -> RawBatch:
        """The messages of ``batch`` that decode one by one (a garbled payload in a chunk whose
        compression has no checksum, say), with a warning counting the others, which are dropped."""
        good = []
        for i in range(len(batch)):
            one = RawBatch(
                batch.conn,
                batch.log_time[i : i + 1],
                batch.buf,
                batch.starts[i : i + 1],
                batch.sizes[i : i + 1],
            )
            try:
                self._decode(conn, one, rule)
            except Damaged:
                continue
            good.append(i)
        idx = np.asarray(good, dtype=np.int64)
        bad = np.setdiff1d(np.arange(len(batch)), idx)
        first = int(batch.log_time[bad[0]]) if len(bad) else 0
        self.warnings.append(
            f"{exc.place}: {len(bad)} of {len(batch)} messages in one batch do not decode ({exc.problem}; "
            f"the first at log time {first} ns); dropped, the other {len(idx)} kept"
        )
        return RawBatch(batch.conn, batch.log_time[idx], batch.buf, batch.starts[idx], batch.sizes[idx])

    def _decode(self, conn: Connection, batch: RawBatch, rule: StreamRule | None) -> dict | None:
        if conn.encoding not in ("cdr", "ros1", "json"):
            self.warn_once(
                f"enc:{conn.topic}",
                f"{conn.topic}: messages of encoding {conn.encoding or 'none'!r} are counted, not decoded",
            )
            return None
        if conn.encoding in ("cdr", "ros1") and conn.msgtype not in self.raw.typestore.fielddefs:
            self.warn_once(
                f"type:{conn.topic}",
                f"{conn.topic}: no definition of message type {conn.msgtype} in the file or the "
                "default typestores; its messages are counted, not decoded",
            )
            return None
        try:
            if conn.encoding == "json":
                return flatten_messages([json.loads(batch.payload(i)) for i in range(len(batch))])
            # a tf batch whose messages all hold the same number of transforms has one layout
            # too (the usual case: one transform each); only a ragged one takes the generic path
            key = (conn.msgtype, rule.field if rule else "")
            if key not in self._wants:  # one filter per type: the layouts are remembered by it
                self._wants[key] = m.wanted_paths(*key)
            try:
                return decode_columns(
                    self.raw.typestore,
                    conn.msgtype,
                    conn.encoding,
                    batch.buf,
                    batch.starts,
                    batch.sizes,
                    self._wants[key],
                    rows=batch.rows,
                    plans=self._plans,
                )
            except Ragged:
                pass
            deser = (
                self.raw.typestore.deserialize_cdr
                if conn.encoding == "cdr"
                else self.raw.typestore.deserialize_ros1
            )
            msgs = [deser(batch.payload(i), conn.msgtype) for i in range(len(batch))]
            return flatten_messages(msgs)
        except PayloadError as exc:
            raise Damaged(f"topic {conn.topic}", f"{exc} cannot be decoded as {conn.msgtype}") from None
        except _UNDECODABLE as exc:
            raise Damaged(f"topic {conn.topic}", f"cannot decode a {conn.msgtype} message: {exc}") from None

    # -- mapping ----------------------------------------------------------------------
    def _acc(
        self, name: str, topic: str, columns, units, frame: str, rule, sized: bool = True
    ) -> _Acc | None:
        """The stream ``name``, made on its first batch; ``sized``: one message is one sample, so
        the topic's expected message count sizes its arrays."""
        acc = self.accs.get(name)
        if acc is None:
            capacity = self.expected.get(topic, 0) if sized else 0
            stamps = self.spec.time_source(rule) == "header"
            series = _Series(len(tuple(columns)), capacity, stamps)
            acc = self.accs[name] = _Acc(topic, tuple(columns), tuple(units), frame, rule, series)
        elif acc.columns != tuple(columns):
            self.warn_once(
                f"cols:{name}",
                f"{topic}: messages with other fields than the first ({len(columns)} vs "
                f"{len(acc.columns)} columns) were dropped from stream {name}",
            )
            return None
        return acc

    def _frame(self, cols: dict, topic: str, key: str = "header.frame_id") -> str:
        col = cols.get(key)
        if not isinstance(col, StringColumn) or not len(col):
            return ""
        if not col.is_constant():
            self.warn_once(
                f"frame:{topic}:{key}", f"{topic}: frame changes within the log; the first is kept"
            )
        return col.item(0)

    def _add_plain(self, conn, batch, cols, rule, name, info) -> None:
        prefix, kind = m.DEFAULT_TYPES.get(conn.msgtype, ("", None))
        if rule and rule.field:
            prefix = rule.field.rstrip(".") + "."
            kind = m.SUBTYPE_KINDS.get(self._type_at(conn.msgtype, rule.field))
        if kind is not None and all(prefix + f in cols for f in kind.fields):
            # the fields, each copied once into the stream's array (m.kind_values, without its stack)
            columns, units, values = kind.columns, kind.units, [cols[prefix + f] for f in kind.fields]
        elif conn.msgtype == m.MULTI_ARRAY and not (rule and rule.field):
            data = cols.get("data")
            if not isinstance(data, np.ndarray):
                return
            labels = [k for k in cols if k.startswith("layout.dim[") and k.endswith("].label")]
            names = [cols[k].item(0) for k in labels] if len(labels) == data.shape[1] else []
            columns = (
                tuple(names)
                if names and len(set(names)) == len(names)
                else tuple(f"data[{i}]" for i in range(data.shape[1]))
            )
            units, values = ("",) * len(columns), data.astype(np.float64)
        else:
            names, values = m.numeric_columns(cols, prefix if rule and rule.field else "")
            if not names:
                self._add_events(conn, batch, cols)
                return
            columns, units = tuple(names), ("",) * len(names)
        if rule and rule.units:
            units = rule.units
        frame = rule.frame if rule and rule.frame is not None else self._frame(cols, conn.topic)
        acc = self._acc(name, conn.topic, columns, units, frame, rule)
        if acc is not None:
            acc.series.add(batch.log_time, m.stamp_ns(cols), values)
            info.streams.add(name)

    def _type_at(self, msgtype: str, path: str) -> str:
        """The message type found at a dotted field path (for a mapping's ``field``)."""
        typ = msgtype
        for part in path.strip(".").split("."):
            fields = dict(self.raw.typestore.fielddefs.get(typ, ([], []))[1])
            kind, desc = fields.get(part, (None, None))
            if kind != 2:  # not a nested message
                return ""
            typ = desc
        return typ

    def _add_joints(self, conn, batch, cols, rule, name, info) -> None:
        n_joints = cols["position"].shape[1] if isinstance(cols.get("position"), np.ndarray) else 0
        joint_names = []
        for i in range(n_joints):
            col = cols.get(f"name[{i}]")
            if not isinstance(col, StringColumn) or not col.is_constant():
                self.warn_once(f"joints:{conn.topic}", f"{conn.topic}: joint names change; batch dropped")
                return
            joint_names.append(col.item(0))
        frame = rule.frame if rule and rule.frame is not None else self._frame(cols, conn.topic)
        stamp = m.stamp_ns(cols)
        for field_name, suffix, unit in (
            ("position", "", "rad"),
            ("velocity", "/velocity", "rad/s"),
            ("effort", "/effort", "N·m"),
        ):
            values = cols.get(field_name)
            if not isinstance(values, np.ndarray) or values.shape[1] == 0 or values.shape[1] != n_joints:
                continue
            acc = self._acc(name + suffix, conn.topic, joint_names, (unit,) * n_joints, frame, rule)
            if acc is not None:
                acc.series.add(batch.log_time, stamp, values.astype(np.float64))
                info.streams.add(name + suffix)

    def _add_tf(self, conn, batch, cols, rule, info) -> None:
        # one stream per child frame, expressed in the parent frame the transform states
        i = 0
        while f"transforms[{i}].child_frame_id" in cols:
            p = f"transforms[{i}]."
            child = cols[p + "child_frame_id"]
            parent = cols[p + "header.frame_id"]
            values = m.kind_values(cols, p + "transform.", m.TRANSFORM)
            stamp = m.stamp_ns(cols, p + "header.")
            valid = cols.get(p + "_present")
            for key in sorted(set(child.tolist())):
                rows = np.array([c == key for c in child.tolist()])
                if valid is not None:
                    rows &= valid.astype(bool)
                if not rows.any():
                    continue
                name = (rule.name + "/" if rule else "tf/") + key.lstrip("/")
                frame = parent.item(int(np.flatnonzero(rows)[0]))
                # a transform message holds several frames: its count does not size one stream
                acc = self._acc(name, conn.topic, m.POSE_COLUMNS, m.POSE_UNITS, frame, rule, sized=False)
                if acc is not None:
                    acc.series.add(batch.log_time[rows], stamp[rows], values[rows])
                    info.streams.add(name)
            i += 1

    def _add_events(self, conn, batch, cols) -> None:
        texts = [k for k, v in cols.items() if isinstance(v, StringColumn) and not k.startswith("header.")]
        strings = {k: cols[k].tolist() for k in texts}
        for i, t_ns in enumerate(batch.log_time.tolist()):
            self.events.append(Event(t_ns, conn.topic, {k: v[i] for k, v in strings.items()}))

    def _add_meta(self, conn, batch) -> None:
        cols = self._decode(conn, batch, None)
        if cols and isinstance(cols.get("data"), StringColumn):
            for text in cols["data"].tolist():
                try:
                    self.meta_payloads.append(json.loads(text))
                except (ValueError, RecursionError):  # JSONDecodeError is a ValueError
                    self.warn_once("meta", f"{META_TOPIC}: a message is not valid JSON and was ignored")

    # -- the result -------------------------------------------------------------------
    def finish(self) -> Log:
        meta: dict = {}
        described: dict[str, dict] = {}
        events = list(self.events)
        segments: list[Segment] = []
        for payload in self.meta_payloads:
            try:  # our writer's description of the log; a damaged one is ignored, with a warning
                parts = _meta_parts(payload)
            except (*_UNDECODABLE, AttributeError) as exc:
                self.warn_once(
                    "meta-bad", f"{META_TOPIC}: a message is not a log description ({exc}); ignored"
                )
                continue
            meta.update(parts[0])
            described.update(parts[1])
            events += parts[2]
            segments += parts[3]
        segments += self.labels.segments()
        streams = []
        for name in sorted(self.accs):
            acc = self.accs.pop(name)
            stream = self._stream(name, acc)
            if stream is None:
                continue
            d = described.get(name)
            if d is not None:
                # our own writer said what ROS types cannot: the original names and units
                try:
                    stream = Stream(
                        d.get("name", name),
                        stream.t_ns,
                        stream.values,
                        tuple(d["columns"]),
                        tuple(d["units"]),
                        d.get("frame", stream.frame),
                    )
                except (*_UNDECODABLE, AttributeError) as exc:
                    self.warn_once(
                        f"desc:{name}", f"{META_TOPIC}: the description of {name} does not fit ({exc})"
                    )
            streams.append(stream)
        names = {s.name for s in streams}
        for name, d in described.items():
            try:
                if d.get("name", name) not in names:
                    # a stream with no samples has no messages, only its description
                    k = len(d["columns"])
                    streams.append(
                        Stream(
                            d.get("name", name),
                            np.empty(0, np.int64),
                            np.empty((0, k)),
                            tuple(d["columns"]),
                            tuple(d["units"]),
                            d.get("frame", ""),
                        )
                    )
                    names.add(streams[-1].name)
            except (*_UNDECODABLE, AttributeError) as exc:
                self.warn_once(f"desc:{name}", f"{META_TOPIC}: the description of {name} is damaged ({exc})")
        # the container reader may have added warnings (salvage) while the batches were read
        warnings = list(dict.fromkeys(list(self.raw.warnings) + self.warnings + self.labels.warnings))
        if not self.meta_payloads:
            # a foreign file: say where the log came from. Our own files carry their metadata,
            # the original source included, so that read(write(log)) == log.
            meta.setdefault("source", self.raw.path)
            if self.spec.source:
                meta.setdefault("mapping", self.spec.source)
        return Log.from_streams(streams, events, segments, meta, warnings)

    def _stream(self, name: str, acc: _Acc) -> Stream | None:
        # the arrays are this stream's own (made or joined by the series): changed in place
        log_time, stamp, values = acc.series.take()
        if log_time.size > 1 and np.any(log_time[1:] < log_time[:-1]):
            order = np.argsort(log_time, kind="stable")
            log_time, values = log_time[order], values[order]
            stamp = stamp[order] if stamp is not None else None
            self.warn_once(
                f"order:{name}", f"{name}: messages were stored out of time order; ordered by log time"
            )
        t = stamp if stamp is not None else log_time
        del log_time  # not needed past the ordering: freed before the checks' temporaries
        offset = self.spec.offset_ns(acc.rule)
        if offset:
            t += offset
        if acc.rule and acc.rule.scale != 1.0:
            values *= acc.rule.scale
        self._check_times(name, t, "header stamps" if stamp is not None else "log times")
        return Stream(name, t, values, acc.columns, acc.units, acc.frame)

    def _check_times(self, name: str, t: np.ndarray, what: str) -> None:
        if t.size < 2:
            return
        dt = np.diff(t)
        back = int(np.count_nonzero(dt < 0))
        dup = int(np.count_nonzero(dt == 0))
        if back:
            i = int(np.flatnonzero(dt < 0)[0]) + 1
            self.warnings.append(
                f"{name}: {back} {what} go backwards (first at sample {i}); kept as recorded"
            )
        if dup:
            self.warnings.append(f"{name}: {dup} duplicate {what}")
        pos = dt[dt > 0]
        if pos.size >= 10:
            med = _median(pos)
            gaps = np.flatnonzero(dt > 10 * med)
            if gaps.size:
                g = int(gaps[0])
                self.warnings.append(
                    f"{name}: {gaps.size} gaps longer than 10x the median period; the first, "
                    f"{dt[g] / 1e9:.3f} s, after sample {g}"
                )


def _median(a: np.ndarray) -> float:
    """``np.median`` of a 1-D array that may be reordered: partitioned in place, not copied (the
    time checks of a long stream need no second copy of its intervals). The middle values are
    averaged with ``np.mean``, as ``np.median`` does, so the result is the same to the bit."""
    n = a.shape[0]
    half = n // 2
    if n % 2:
        a.partition(half)
        return float(np.mean(a[half : half + 1]))
    a.partition([half - 1, half])
    return float(np.mean(a[half - 1 : half + 1]))


def _meta_parts(payload: dict) -> tuple[dict, dict, list[Event], list[Segment]]:
    """(metadata, stream descriptions, events, segments) of one message of the meta topic."""
    meta = dict(payload.get("metadata", {}))
    described = {str(k): dict(v) for k, v in dict(payload.get("streams", {})).items()}
    events = [Event.from_json(e) for e in payload.get("events", [])]
    segments = [Segment.from_json(s) for s in payload.get("segments", [])]
    return meta, described, events, segments


def assemble(
    raw: RawLog, mapping: MappingSpec | None = None, batches: Iterable[RawBatch] | None = None
) -> Log:
    """Decode and map every batch of ``raw`` into a ``Log``."""
    asm = Assembler(raw, mapping)
    for batch in raw.batches if batches is None else batches:
        asm.add(batch)
    return asm.finish()


def topic_table(asm: Assembler) -> list[dict]:
    """Per topic: type, message count and the streams it became (for ``replay inspect``)."""
    return [
        {
            "topic": t.topic,
            "type": t.msgtype,
            "count": t.count,
            "stream": sorted(t.streams)[0] if t.streams else None,
        }
        for t in sorted(asm.topics.values(), key=lambda t: t.topic)
    ]
