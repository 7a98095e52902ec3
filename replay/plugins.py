"""The one registry mechanism: registered names, entry points and ``module:attr`` / ``file.py:attr`` specs.

Every extension point of the workbench (pipelines, metrics, scenarios, studies, label sets,
rerun view hooks, bench sections and demos: the groups ``hrc_replay.pipelines``, ``.metrics``,
``.scenarios``, ``.studies``, ``.label_sets``, ``.views``, ``.bench``, ``.demos``) is a
:class:`Registry`. A name is found, in this order:

1. registered in this process with the registry's decorator (``--plugin`` modules,
   ``HRC_REPLAY_PLUGINS``, modules named by entry points);
2. an entry point of the group ``hrc_replay.<kind>`` of any installed distribution (ours are
   declared in our own pyproject.toml, as an outside package's would be), loaded only when its
   name is asked for, or when the whole list is; an entry point naming a module (no ``:attr``) is
   imported to learn the names it registers;
3. a spec: ``package.module:attr`` or ``path/to/file.py:attr``. A file is imported under a module
   name derived from its absolute path, so the same file is the same module in every process,
   which is what lets a Dask worker unpickle what it made.

A job carries the spec, never the object: a worker resolves it again (``load_plugins`` first for
the modules that register on import). :func:`provenance` says, for each spec used, the file's
sha256 and the installed distribution it came from, for run manifests and resume keys.

Errors are of two kinds. :class:`PluginError` is bad input (an unknown name, a missing file or
attribute): one line, exit status 2. :class:`PluginFailure` wraps an exception raised inside a
user's own code (a factory, a metric, a scenario): the command line prints the traceback of the
user's frames and exits 1.
"""

from __future__ import annotations

import functools
import hashlib
import importlib
import importlib.util
import os
import re
import sys
import traceback
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from importlib.metadata import entry_points
from pathlib import Path
from types import ModuleType
from typing import Any, Generic, TypeVar

T = TypeVar("T")


@functools.lru_cache(maxsize=128)
def _group_entry_points(group: str, path: tuple[str, ...]) -> tuple[Any, ...]:
    """The installed entry points of ``group``, found once per ``sys.path``: importlib.metadata reads
    every distribution's metadata on each call, and a study asks for its scenarios many times (a
    package installed into a folder already on the path is seen by the next process)."""
    return tuple(entry_points(group=group))


GROUP_PREFIX = "hrc_replay."
ENV_VAR = "HRC_REPLAY_PLUGINS"
#: the module name a file plugin is imported under: a prefix, the file's stem and its path's hash
FILE_MODULE_PREFIX = "hrc_replay_file_"
_SPEC = re.compile(r"^(?P<target>[^:]+\.py|[A-Za-z_][\w.]*):(?P<attr>[A-Za-z_][\w.]*)$")


class PluginError(ValueError):
    """A name, spec or plugin module that cannot be found or loaded: bad input, one line."""


class PluginFailure(Exception):
    """An exception raised inside a plugin's own code; ``plugin`` names it, ``__cause__`` is it."""

    def __init__(self, plugin: str, what: str, exc: BaseException):
        self.plugin, self.what = plugin, what
        super().__init__(f"{what} {plugin!r} raised {type(exc).__name__}: {' '.join(str(exc).split())}")
        self.__cause__ = exc

    def user_traceback(self) -> str:
        """The traceback of the plugin's own frames (ours and the libraries' left out)."""
        exc = self.__cause__
        assert exc is not None
        return format_user_traceback(exc)


def format_user_traceback(exc: BaseException) -> str:
    """``exc``'s traceback cut to the frames in plugin code (all of it when none is)."""
    found = blame(exc)
    lines = traceback.format_list(found[1]) if found else traceback.format_tb(exc.__traceback__)
    return "".join(["Traceback (the plugin's own frames):\n", *lines, *traceback.format_exception_only(exc)])


_USER_SOURCES: dict[Path, str] = {}  # a plugin's file or package folder -> the plugin as given


def _note_source(module: ModuleType, plugin: str) -> None:
    """Remember where a plugin's code lies, to tell its frames in a traceback from ours."""
    name = getattr(module, "__name__", "")
    top_name = name.split(".")[0]
    if top_name == "replay" or top_name in sys.stdlib_module_names or top_name == "builtins":
        return  # our own code, or an object of a standard class (a Path) named by an entry point
    top = sys.modules.get(name.split(".")[0], module)
    file = getattr(top, "__file__", None)
    if not file:
        return
    path = Path(file).resolve()
    _USER_SOURCES.setdefault(path.parent if path.name == "__init__.py" else path, plugin)


def blame(exc: BaseException) -> tuple[str, list[traceback.FrameSummary]] | None:
    """The plugin whose code raised ``exc`` and the traceback's frames in plugin code, or None
    when no frame lies in a plugin's file or package."""
    frames = traceback.extract_tb(exc.__traceback__)
    mine, who = [], ""
    for f in frames:
        path = Path(f.filename).resolve()
        for src, plugin in _USER_SOURCES.items():
            if path == src or path.is_relative_to(src):
                mine.append(f)
                who = plugin
                break
    return (who, mine) if mine else None


def is_ours(obj: Any) -> bool:
    """Whether ``obj`` (a function, class or value) is defined in this package, not in a plugin."""
    module = getattr(obj, "__module__", "") or ""
    return module == "replay" or module.startswith("replay.")


def call_plugin(plugin: str, what: str, fn: Callable[..., T], *args: Any, **kwargs: Any) -> T:
    """``fn(*args, **kwargs)``. An exception raised in a plugin's code is a :class:`PluginFailure`
    naming ``plugin`` (a bug to show, not bad input); ours propagate as they are (a ``ValueError``
    of ours is bad input)."""
    if is_ours(fn):
        return fn(*args, **kwargs)
    try:
        return fn(*args, **kwargs)
    except Exception as exc:
        raise PluginFailure(plugin, what, exc) from exc


def is_spec(text: str) -> bool:
    """Whether ``text`` is a ``module:attr`` or ``file.py:attr`` spec rather than a registered name."""
    return bool(_SPEC.match(text.strip()))


def file_module_name(path: str | Path) -> str:
    """The stable module name of a plugin file: the same file gives the same name in every process."""
    p = Path(path).resolve()
    digest = hashlib.sha256(str(p).encode()).hexdigest()[:12]
    stem = re.sub(r"\W", "_", p.stem)
    return f"{FILE_MODULE_PREFIX}{stem}_{digest}"


_IMPORTED: dict[str, str] = {}  # a file plugin's module name -> its source's sha256 when imported
_RELOADING: list[str] = []  # file plugins being imported again: their registrations replace the old


def import_file(path: str | Path) -> ModuleType:
    """Import a Python file as a module, under :func:`file_module_name`: once per process, and again
    when its source has changed since (a long-lived Dask worker must run the code a job's key names)."""
    p = Path(path).expanduser().resolve()
    if not p.is_file():
        raise PluginError(f"{path}: no such plugin file")
    name = file_module_name(p)
    sha = source_sha256(p)
    if name in sys.modules and _IMPORTED.get(name) == sha:
        return sys.modules[name]
    again = name in sys.modules
    spec = importlib.util.spec_from_file_location(name, p)
    if spec is None or spec.loader is None:
        raise PluginError(f"{path}: cannot be imported as a Python module")
    module = importlib.util.module_from_spec(spec)
    old = sys.modules.get(name)
    sys.modules[name] = module  # before executing: dataclasses and pickle look the module up
    _USER_SOURCES.setdefault(p, str(path))
    if again:
        _RELOADING.append(name)
    try:
        spec.loader.exec_module(module)
    except Exception as exc:
        if old is not None:
            sys.modules[name] = old
        else:
            del sys.modules[name]
        raise PluginFailure(str(path), "plugin file", exc) from exc
    finally:
        if again:
            _RELOADING.remove(name)
    _IMPORTED[name] = sha
    return module


def import_module(target: str) -> ModuleType:
    """A module by dotted name or ``.py`` path; a missing one is a :class:`PluginError`."""
    if target.endswith(".py"):
        return import_file(target)
    try:
        module = importlib.import_module(target)
    except ModuleNotFoundError as exc:
        if exc.name and (target == exc.name or target.startswith(exc.name + ".")):
            raise PluginError(f"{target}: no such module (is it installed, or on PYTHONPATH?)") from None
        raise PluginFailure(target, "plugin module", exc) from exc
    except Exception as exc:
        raise PluginFailure(target, "plugin module", exc) from exc
    _note_source(module, target)
    return module


def load_spec(spec: str) -> Any:
    """The object a ``module:attr`` or ``file.py:attr`` spec names (``attr`` may be dotted)."""
    m = _SPEC.match(spec.strip())
    if not m:
        raise PluginError(f"{spec!r} is not a spec: write package.module:attr or path/to/file.py:attr")
    if m["target"].endswith(".py") and not Path(m["target"]).expanduser().is_file():
        raise PluginError(f"{spec}: no such file {m['target']}")  # the spec named, not the file alone
    try:
        obj: Any = import_module(m["target"])
    except PluginError as exc:  # a module that is not there: the line names the spec too
        raise PluginError(f"{spec}: {exc}") from None
    for part in m["attr"].split("."):
        if not hasattr(obj, part):
            raise PluginError(f"{spec}: {m['target']} has no attribute {part!r}")
        obj = getattr(obj, part)
    return obj


def as_given(spec: str) -> str:
    """A resolved spec as a user would write it, machine-independent: a file by its name only."""
    if not is_spec(spec):  # a name, a dotted module, or a plugin file loaded whole
        return Path(spec).name if spec.endswith(".py") else spec
    target, _, attr = spec.rpartition(":")
    return f"{Path(target).name}:{attr}" if target.endswith(".py") else spec


def resolve(spec: str) -> str:
    """``spec`` with a relative file path made absolute (what a job carries to a worker); names and
    module specs unchanged."""
    m = _SPEC.match(spec.strip())
    if not m or not m["target"].endswith(".py"):
        return spec
    return f"{Path(m['target']).expanduser().resolve()}:{m['attr']}"


# --- modules that register on import: --plugin and HRC_REPLAY_PLUGINS ---------------------------

_LOADED: list[str] = []  # resolved, in load order


def load_plugins(targets: Iterable[str] = (), env: bool = True) -> list[str]:
    """Import plugin modules (dotted names or ``.py`` files) that register with the decorators, and
    those ``HRC_REPLAY_PLUGINS`` names (``:``-separated) when ``env``; each once. Returns every
    plugin loaded so far (resolved: absolute paths), for a job to carry to its workers."""
    names = list(targets)
    if env:
        names += [t for t in os.environ.get(ENV_VAR, "").split(":") if t.strip()]
    for target in names:
        target = target.strip()
        key = str(Path(target).expanduser().resolve()) if target.endswith(".py") else target
        if key in _LOADED and not key.endswith(".py"):
            continue
        import_module(key)  # a file again: imported anew where its source changed
        if key not in _LOADED:
            _LOADED.append(key)
    return list(_LOADED)


def loaded_plugins() -> tuple[str, ...]:
    return tuple(_LOADED)


# --- registries -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class Found(Generic[T]):
    """What a name or spec resolved to, and where it came from."""

    name: str
    obj: T
    origin: str  # "registered", "entry point <dist>" or "spec"


def instance_of(cls: type[T]) -> Callable[[str, Any], T]:
    """An ``adapt`` for a registry whose entries are instances of ``cls``: anything else named by an
    entry point or spec is a one-line error saying what was expected."""

    def adapt(name: str, obj: Any) -> T:
        if isinstance(obj, cls):
            return obj
        where = f"{cls.__module__}.{cls.__qualname__}"
        raise PluginError(f"{name}: names a {type(obj).__name__}, where a {where} is expected")

    return adapt


class Registry(Generic[T]):
    """Named objects of one kind, found by name, entry point (group ``hrc_replay.<kind>``) or spec.

    ``builtin`` imports our own modules that register on import (called once, lazily).
    ``adapt(name, obj)`` turns what an entry point or spec gives (a factory, a function) into the
    registry's object, or raises :class:`PluginError` saying what was expected.
    """

    def __init__(
        self,
        kind: str,
        what: str,
        builtin: Callable[[], None] | None = None,
        adapt: Callable[[str, Any], T] | None = None,
        how_to_add: str = "",
    ):
        self.kind, self.what = kind, what
        self.group = GROUP_PREFIX + kind
        self._builtin, self._builtin_done = builtin, builtin is None
        self._adapt = adapt or (lambda name, obj: obj)
        self._items: dict[str, T] = {}
        self._entry_done: set[str] = set()
        self.how_to_add = how_to_add or (
            f"add one with a spec (package.module:attr or file.py:attr), --plugin MODULE, "
            f"or an entry point in the group {self.group!r}"
        )

    def registered(self, name: str) -> bool:
        """Whether ``name`` is registered in this process (entry points not looked at)."""
        return name in self._items

    def add(self, name: str, obj: T) -> T:
        """Register ``obj`` under ``name``; a second registration of a name is an error (but for a
        plugin file imported again because its source changed: its new objects replace the old)."""
        if name in self._items and self._items[name] is not obj and not _RELOADING:
            raise ValueError(f"{self.what} {name!r} is registered twice")
        self._items[name] = obj
        return obj

    def _ensure_builtin(self) -> None:
        if not self._builtin_done:
            self._builtin_done = True
            assert self._builtin is not None
            self._builtin()

    def _entry_points(self) -> dict[str, Any]:
        """Entry points that name one object (``module:attr``), by name."""
        return {ep.name: ep for ep in _group_entry_points(self.group, tuple(sys.path)) if ":" in ep.value}

    def _load_modules(self) -> None:
        """Import the entry points that name a module: it registers its objects on import (a study's
        pipelines or metrics module), so the names it holds are known only then."""
        for ep in _group_entry_points(self.group, tuple(sys.path)):
            if ":" not in ep.value:
                self._load_entry(ep)

    def _load_entry(self, ep: Any) -> None:
        if ep.name in self._entry_done or (":" in ep.value and ep.name in self._items):
            return
        self._entry_done.add(ep.name)
        try:
            obj = ep.load()
        except ModuleNotFoundError as exc:
            raise PluginError(f"entry point {ep.name}={ep.value} ({self.group}): {exc}") from None
        except Exception as exc:
            raise PluginFailure(f"{ep.name}={ep.value}", f"{self.what} entry point", exc) from exc
        module = obj if isinstance(obj, ModuleType) else sys.modules.get(getattr(obj, "__module__", ""))
        if module is not None:
            _note_source(module, f"{ep.name}={ep.value}")
        if isinstance(obj, ModuleType):  # a module that registers on import
            return
        if ep.name not in self._items:
            self.add(ep.name, self._adapt(ep.name, obj))

    def names(self) -> list[str]:
        """Every known name: registered ones (modules named by entry points imported first) and the
        entry points that name one object (not imported), sorted."""
        self._ensure_builtin()
        self._load_modules()
        return sorted({*self._items, *self._entry_points()})

    def items(self) -> dict[str, T]:
        """Every known object by name, entry points loaded."""
        self._ensure_builtin()
        self._load_modules()
        for ep in self._entry_points().values():
            self._load_entry(ep)
        return dict(sorted(self._items.items()))

    def get(self, name: str) -> T:
        """The object registered as, or named by the spec, ``name``."""
        return self.find(name).obj

    def find(self, name: str) -> Found[T]:
        name = name.strip()
        self._ensure_builtin()
        if name in self._items:
            return Found(name, self._items[name], "registered")
        eps = self._entry_points()
        if name in eps:
            self._load_entry(eps[name])
            if name in self._items:
                return Found(name, self._items[name], f"entry point {eps[name].value}")
        self._load_modules()
        if name in self._items:
            return Found(name, self._items[name], "registered")
        if is_spec(name):
            obj = self._adapt(name, load_spec(name))
            return Found(name, obj, "spec")
        known = ", ".join(self.names()) or "none"
        raise PluginError(f"unknown {self.what} {name!r}; known: {known}; {self.how_to_add}")

    def __contains__(self, name: str) -> bool:
        return name in self.names()


# --- provenance -----------------------------------------------------------------------------------


def _distribution(module: str) -> dict[str, str]:
    """The installed distribution that provides the top-level package of ``module``, or {}."""
    return dict(_top_distribution(module.split(".")[0], tuple(sys.path)))


@functools.lru_cache(maxsize=64)
def _top_distribution(top: str, path: tuple[str, ...]) -> tuple[tuple[str, str], ...]:
    # cached: packages_distributions() reads every installed distribution's file list (a quarter
    # of a second in our environment), and a sweep asks for each job's plugins several times
    from importlib.metadata import PackageNotFoundError, packages_distributions, version

    for dist in packages_distributions().get(top, []):
        try:
            return (("name", dist), ("version", version(dist)))
        except PackageNotFoundError:
            continue
    return ()


def source_of(spec: str) -> Path | None:
    """The Python file that defines what ``spec`` (a spec, or a plugin module) names, or None."""
    m = _SPEC.match(spec.strip())
    target = m["target"] if m else spec.strip()
    if target.endswith(".py"):
        return Path(target).expanduser().resolve()
    try:
        found = importlib.util.find_spec(target)
    except (ImportError, ValueError):
        return None
    return (
        Path(found.origin).resolve() if found is not None and found.origin not in (None, "built-in") else None
    )


_SHA: dict[tuple[Path, int, int], str] = {}


def source_sha256(path: Path) -> str:
    """sha256 of a source file, hashed again whenever its modification time or size changes."""
    st = path.stat()
    key = (path, st.st_mtime_ns, st.st_size)
    if key not in _SHA:
        _SHA[key] = hashlib.sha256(path.read_bytes()).hexdigest()
    return _SHA[key]


@functools.lru_cache(maxsize=32)
def _entry_values(group: str, path: tuple[str, ...]) -> dict[str, str]:
    return {ep.name: ep.value for ep in entry_points(group=group)}


def entry_point_target(kind: str, name: str) -> str | None:
    """What the entry point ``name`` of group ``hrc_replay.<kind>`` names (``module:attr`` or a
    module), or None: for the provenance of a plugin named by its entry point's name."""
    return _entry_values(GROUP_PREFIX + kind, tuple(sys.path)).get(name.strip())


def provenance(spec: str, as_given: str | None = None) -> dict[str, Any]:
    """What a run's manifest says of one plugin: the spec as given, its source file's sha256, and the
    distribution (name, version) that installed it, if any. Paths are left out: the same source gives
    the same record wherever it lies."""
    src = source_of(spec)
    rec: dict[str, Any] = {"spec": as_given or spec}
    if src is not None and src.is_file():
        rec["sha256"] = source_sha256(src)
    m = _SPEC.match(spec.strip())
    target = m["target"] if m else spec.strip()
    dist = {} if target.endswith(".py") else _distribution(target)
    if dist:
        rec["distribution"] = dist
    return rec


__all__ = [
    "ENV_VAR",
    "PluginError",
    "PluginFailure",
    "Registry",
    "as_given",
    "blame",
    "call_plugin",
    "entry_point_target",
    "file_module_name",
    "format_user_traceback",
    "import_file",
    "instance_of",
    "is_ours",
    "is_spec",
    "load_plugins",
    "load_spec",
    "loaded_plugins",
    "provenance",
    "resolve",
    "source_of",
]
