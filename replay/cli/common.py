"""What the command groups share: the console, option types, small helpers, and ``Commands``,
the collector a group registers its commands with (``replay.cli`` puts them on the app, with its
error handling), so that no command module imports the app."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console

err = Console(stderr=True, highlight=False, soft_wrap=True)

EXIT_BAD_INPUT = 2
EXIT_PLUGIN_BUG = 1


@dataclass
class Commands:
    """A group's commands, in order: ``@commands.command(name)`` marks a function. ``name`` and
    ``help`` make the group a sub-command (``replay label ...``); without them its commands are the
    app's own."""

    name: str = ""
    help: str = ""
    items: list[tuple[str | None, Callable[..., Any]]] = field(default_factory=list)

    def command(self, name: str | None = None) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
        def deco(fn: Callable[..., Any]) -> Callable[..., Any]:
            self.items.append((name, fn))
            return fn

        return deco


PathArg = Annotated[
    Path, typer.Argument(help="A log: .mcap, ROS1 .bag, ROS2 bag directory, .csv or .parquet.")
]
MappingOpt = Annotated[
    Path | None,
    typer.Option("--mapping", "-m", help="A mapping TOML file (topic or columns -> canonical stream)."),
]


def _saved_labels(store, log: str, annotators: tuple[str, ...]) -> list:
    """Each annotator's current labels of ``log``; an error names one who has none."""
    docs = [store.load(log, name) for name in annotators]
    for d in docs:
        if d.version == 0:
            raise ValueError(f"{store.root}: no labels of {log} by {d.annotator}")
    return docs


def _log_id(log, path: Path) -> str:
    """The id a log's labels are stored under: its ``log_id``, else the file's name without suffix."""
    return str(log.metadata.get("log_id") or path.stem)


def _names(text: str | None) -> list[str]:
    return [x.strip() for x in (text or "").split(",") if x.strip()]


# the command groups register their commands on ``app`` when imported (in the order --help lists them)
