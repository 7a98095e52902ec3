"""Named pipelines: factories found by name, entry point (``hrc_replay.pipelines``) or spec.

A factory takes the pipeline's parameters as keyword arguments and returns a fresh
:class:`~replay.pipelines.base.Pipeline`. Ours register with ``@register``; a user's may too
(in a module loaded with ``--plugin``), or be named by a spec wherever a pipeline name is
accepted: ``replay run LOG -p my_controller.py:make -P gain=0.2``.
"""

from __future__ import annotations

import functools
import inspect
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from ..plugins import PluginError, Registry, call_plugin, is_ours
from .base import Pipeline


@dataclass(frozen=True)
class Entry:
    """A pipeline factory. ``inputs`` are the streams it reads, where declared at registration
    (a spec's factory declares them on the ``Pipeline`` it returns)."""

    name: str
    factory: Callable[..., Pipeline]
    inputs: tuple[str, ...]
    summary: str

    def params(self) -> dict[str, Any]:
        """The factory's keyword parameters and their defaults."""
        sig = inspect.signature(self.factory)
        return {k: p.default for k, p in sig.parameters.items() if p.default is not inspect.Parameter.empty}

    def takes_any(self) -> bool:
        """Whether the factory takes ``**kwargs`` (then any parameter is passed on)."""
        sig = inspect.signature(self.factory)
        return any(p.kind is inspect.Parameter.VAR_KEYWORD for p in sig.parameters.values())

    @property
    def builtin(self) -> bool:
        return is_ours(self.factory)


def _summary(obj: Any) -> str:
    doc = inspect.getdoc(obj) or ""
    return doc.split("\n\n")[0].replace("\n", " ")


def _adapt(name: str, obj: Any) -> Entry:
    if isinstance(obj, Entry):
        return obj
    if isinstance(obj, Pipeline) or not callable(obj):
        raise PluginError(
            f"{name}: a pipeline spec names a factory (a function or class that returns a Pipeline), "
            f"not a {type(obj).__name__}"
        )
    return Entry(name, obj, tuple(getattr(obj, "inputs", ())), _summary(obj))


REGISTRY: Registry[Entry] = Registry(
    "pipelines",
    "pipeline",
    None,  # ours are entry points too, the generic baselines' included (pyproject.toml)
    _adapt,
    how_to_add="name a factory as my_controller.py:make or package.module:make, load a module that "
    "registers with @replay.pipelines.register via --plugin, or declare an entry point in the group "
    "'hrc_replay.pipelines' (see docs/extending.md)",
)


def register(name: str, inputs: tuple[str, ...] = (), summary: str = ""):
    """Decorator: register a pipeline factory under ``name``. ``inputs`` are the streams it reads,
    declared here once: a ``Pipeline`` the factory returns without inputs of its own gets them."""

    def deco(factory: Callable[..., Pipeline]) -> Callable[..., Pipeline]:
        @functools.wraps(factory)
        def made(*args: Any, **kwargs: Any) -> Pipeline:
            pipe = factory(*args, **kwargs)
            if isinstance(pipe, Pipeline) and not pipe.inputs:
                pipe.inputs = tuple(inputs)
            return pipe

        REGISTRY.add(name, Entry(name, made, tuple(inputs), summary or _summary(factory)))
        return made

    return deco


def pipelines() -> dict[str, Entry]:
    """Every known pipeline by name (registered and installed entry points)."""
    return REGISTRY.items()


def find_pipeline(name: str) -> Entry:
    """The factory registered as, or named by the spec, ``name``."""
    return REGISTRY.get(name)


def make_pipeline(name: str, **params: Any) -> Pipeline:
    """A fresh pipeline by name or spec; unknown names and parameters are errors that list the known
    ones. An exception raised inside a plugin's factory is a :class:`PluginFailure` naming it."""
    entry = find_pipeline(name)
    if not entry.takes_any():
        bad = sorted(set(params) - set(entry.params()))
        if bad:
            has = ", ".join(entry.params()) or "none"
            raise ValueError(f"pipeline {name!r} has no parameter {bad[0]!r}; it has: {has}")
    pipe = call_plugin(name, "pipeline", entry.factory, **params)
    if not isinstance(pipe, Pipeline):
        raise PluginError(f"pipeline {name!r}: its factory returned a {type(pipe).__name__}, not a Pipeline")
    return pipe


def parse_params(items: list[str]) -> dict[str, Any]:
    """``["model=rf.skops", "vote=5"]`` as ``{"model": "rf.skops", "vote": 5}``: values that read
    as an int or a float become one, the rest stay text; a malformed item is an error naming it."""
    out: dict[str, Any] = {}
    for item in items:
        name, eq, text = item.partition("=")
        if not eq or not name.strip():
            raise ValueError(f"pipeline parameter {item!r} is not NAME=VALUE")
        value: Any = text.strip()
        for kind in (int, float):
            try:
                value = kind(text)
                break
            except ValueError:
                pass
        out[name.strip()] = value
    return out
