"""Named pipelines: a registry of factories, each with the streams it reads and its parameters."""

from __future__ import annotations

import inspect
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from .base import Pipeline


@dataclass(frozen=True)
class Entry:
    name: str
    factory: Callable[..., Pipeline]
    inputs: tuple[str, ...]
    summary: str

    def params(self) -> dict[str, Any]:
        """The factory's keyword parameters and their defaults."""
        sig = inspect.signature(self.factory)
        return {k: p.default for k, p in sig.parameters.items() if p.default is not inspect.Parameter.empty}


_REGISTRY: dict[str, Entry] = {}


def register(name: str, inputs: tuple[str, ...], summary: str):
    """Decorator: register a pipeline factory under ``name``."""

    def deco(factory: Callable[..., Pipeline]) -> Callable[..., Pipeline]:
        if name in _REGISTRY:
            raise ValueError(f"pipeline {name!r} is registered twice")
        _REGISTRY[name] = Entry(name, factory, inputs, summary)
        return factory

    return deco


def _load_builtin() -> None:
    from . import act_pipelines, assembly, baselines, comanipulation, dnf_pipelines  # noqa: F401 - they register on import


def pipelines() -> dict[str, Entry]:
    _load_builtin()
    return dict(sorted(_REGISTRY.items()))


def make_pipeline(name: str, **params: Any) -> Pipeline:
    """A fresh pipeline by name; unknown names and parameters are errors that list the known ones."""
    known = pipelines()
    if name not in known:
        raise ValueError(f"unknown pipeline {name!r}; known: {', '.join(known)}")
    entry = known[name]
    bad = sorted(set(params) - set(entry.params()))
    if bad:
        raise ValueError(
            f"pipeline {name!r} has no parameter {bad[0]!r}; it has: {', '.join(entry.params())}"
        )
    return entry.factory(**params)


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
