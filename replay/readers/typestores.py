"""Message definitions: from the file first, then rosbags' bundled typestores.

A file's own definitions (MCAP schemas, ROS1 connection records, ROS2
``message_definitions``) are registered into an empty store; any type they mention but do
not define, and any type with no definition at all, is then taken from rosbags' store for
the file's ROS generation. A type found nowhere is left out; the assembler then says
which type is missing.
"""

from __future__ import annotations

from functools import lru_cache

from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore
from rosbags.typesys.base import TypesysError
from rosbags.typesys.store import Typestore

_NAME, _ARRAY, _SEQUENCE = 2, 3, 4


@lru_cache(maxsize=2)
def _base(ros1: bool) -> Typestore:
    return get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)


def base_store(ros1: bool) -> Typestore:
    """A new store holding rosbags' types for a ROS generation (Noetic or Humble).

    The compiled types are shared with a per-process copy: ``get_typestore`` would look up
    every one of several hundred classes again on each file (3 ms, more than a small bag)."""
    base = _base(ros1)
    store = get_typestore(Stores.EMPTY)
    store.fielddefs.update(base.fielddefs)
    store.types.update(base.types)
    return store


def add_over(store: Typestore, msgtype: str, text: str) -> list[str]:
    """Add the types of a ``.msg`` definition (with its ``MSG:`` sections) that ``store`` lacks.

    Parsed and compiled once per process. Returns the names of the types ``store`` already
    holds with other fields (compared as rosbags' ``register`` does, names case-folded); those
    keep the store's definition. Raises what rosbags' parser or compiler raises on bad text."""
    name = ros2_name(msgtype)
    types = _parse(text, name, "msg")
    compiled = _compiled(("file", text, name, "msg"), tuple(sorted(types)))
    clashes = []
    for typename in types:
        have = store.fielddefs.get(typename)
        if have is not None and _folded(have) != _folded(compiled.fielddefs[typename]):
            clashes.append(typename)
    _insert(store, compiled)
    return clashes


def _folded(fielddef: tuple) -> list:
    return [(f[0].lower(), f[1]) for f in fielddef[1]]


def ros2_name(msgtype: str) -> str:
    """``pkg/Type`` (ROS1 style) -> ``pkg/msg/Type`` (rosbags' form); others unchanged."""
    parts = msgtype.split("/")
    return f"{parts[0]}/msg/{parts[1]}" if len(parts) == 2 else msgtype


class TypeCollector:
    """Builds one file's typestore; ``warnings`` says which definitions could not be used."""

    def __init__(self, ros1: bool) -> None:
        self.store = get_typestore(Stores.EMPTY)
        self.ros1 = ros1
        self.warnings: list[str] = []

    def add_msgdef(self, msgtype: str, text: str, fmt: str = "msg") -> None:
        """Register a definition given as ``.msg`` text (with ``MSG:`` sections) or IDL."""
        name = ros2_name(msgtype)
        if name in self.store.fielddefs or not text.strip():
            return
        try:
            types = _parse(text, name, fmt)
        except MemoryError:
            raise
        except Exception as exc:  # rosbags raises several parser error types
            self.warnings.append(f"the definition of {msgtype} in the file cannot be parsed: {exc}")
            return
        new = tuple(sorted(k for k in types if k not in self.store.fielddefs))
        try:
            _insert(self.store, _compiled(("file", text, name, fmt), new))
        except TypesysError as exc:
            self.warnings.append(f"the definition of {msgtype} in the file conflicts: {exc}")
        except MemoryError:
            raise
        except Exception as exc:  # rosbags compiles each type: a damaged name fails there
            self.warnings.append(f"the definition of {msgtype} in the file cannot be used: {exc}")

    def finish(self, needed: set[str]) -> Typestore:
        """Fill in, from rosbags' store, every needed type and dependency the file lacks."""
        base = _base(self.ros1)
        missing: dict = {}
        todo = [ros2_name(t) for t in needed]
        for name in list(self.store.fielddefs):
            todo += _refs(self.store.fielddefs[name])
        while todo:
            name = todo.pop()
            if name in self.store.fielddefs or name in missing or name not in base.fielddefs:
                continue
            missing[name] = base.fielddefs[name]
            todo += _refs(base.fielddefs[name])
        if missing:
            _insert(self.store, _compiled(("base", self.ros1), tuple(sorted(missing))))
        return self.store


@lru_cache(maxsize=512)
def _parse(text: str, name: str, fmt: str) -> dict:
    """A definition's types, parsed once per process: a sweep opens many files written with the
    same schemas (the assembly preset opens 45). The result is shared, so callers copy before
    changing it (``add_msgdef`` builds a new dict)."""
    return get_types_from_idl(text) if fmt == "idl" else get_types_from_msg(text, name)


@lru_cache(maxsize=512)
def _compiled(source: tuple, names: tuple[str, ...]) -> Typestore:
    """The types ``names`` of a definition, registered (compiled to Python classes) once per process.

    ``source`` is ``("file", text, name, fmt)``, a definition parsed by ``_parse``, or ``("base",
    ros1)``, rosbags' store. Registering compiles each type with ``exec``, which costs more than
    reading a small file; the same schemas recur in every file of a sweep and in every read of
    one file. The store returned is shared: callers copy its entries (``_insert``)."""
    if source[0] == "file":
        parsed = _parse(*source[1:])
    else:
        parsed = _base(source[1]).fielddefs
    scratch = get_typestore(Stores.EMPTY)
    scratch.register({k: parsed[k] for k in names})
    return scratch


def _insert(store: Typestore, compiled: Typestore) -> None:
    """Add the compiled types to ``store``, as ``Typestore.register`` would (none is there yet)."""
    for name, fielddef in compiled.fielddefs.items():
        if name not in store.fielddefs:
            store.fielddefs[name] = fielddef
            store.types[name] = compiled.types[name]


def _refs(fielddef: tuple) -> list[str]:
    out = []
    for _, (kind, desc) in fielddef[1]:
        if kind == _NAME:
            out.append(desc)
        elif kind in (_ARRAY, _SEQUENCE) and desc[0][0] == _NAME:
            out.append(desc[0][1])
    return out
