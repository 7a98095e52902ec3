"""The ``replay`` command: the app, plugin loading and error handling; the commands, by group, in
this package's modules (``logs``, ``replaying``, ``comparing``, ``learning``, ``labels``, ``bench``,
``new``), each thin over the library.

Every command that reads a log turns a ``LogReadError`` into one line on stderr naming
the file, the place and the problem, and exits with status 2; nothing is half-written. An
exception raised in a plugin's own code prints that code's frames and exits 1.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import wraps
from typing import Annotated, Any

import typer
from typer.core import TyperGroup

from .. import __version__
from ..plugins import PluginError, PluginFailure, blame, format_user_traceback, load_plugins
from ..readers import LogReadError
from .common import EXIT_BAD_INPUT, EXIT_PLUGIN_BUG, Commands, err

GLOBAL_FLAGS = ("--debug",)
GLOBAL_OPTIONS = ("--plugin",)


class _Group(TyperGroup):
    """The app's group: ``--plugin X`` and ``--debug`` are accepted anywhere on the line (before
    or after the command), as the app's own options."""

    def parse_args(self, ctx: Any, args: list[str]) -> list[str]:
        front, rest, i = [], [], 0
        while i < len(args):
            a = args[i]
            if a == "--":
                rest += args[i:]
                break
            if a in GLOBAL_FLAGS:
                front.append(a)
            elif a in GLOBAL_OPTIONS and i + 1 < len(args):
                front += [a, args[i + 1]]
                i += 1
            elif a.split("=", 1)[0] in GLOBAL_OPTIONS and "=" in a:
                front.append(a)
            else:
                rest.append(a)
            i += 1
        return super().parse_args(ctx, front + rest)


app = typer.Typer(
    name="replay",
    cls=_Group,
    help="hrc-replay: offline log replay and evaluation for human-robot collaboration research.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

_STATE = {"debug": False}


def _bug_in_plugin(exc: BaseException) -> None:
    """An exception raised in a user's plugin: what raised it, the plugin's own frames, exit 1."""
    if isinstance(exc, PluginFailure):
        err.print(f"error: {exc}", markup=False)
        cause = exc.__cause__ or exc
    else:
        who = blame(exc)
        plugin = who[0] if who else "?"
        err.print(
            f"error: plugin {plugin!r} raised {type(exc).__name__}: {' '.join(str(exc).split())}",
            markup=False,
        )
        cause = exc
    err.print(format_user_traceback(cause).rstrip(), markup=False)
    err.print("(a bug in the plugin's code, not bad input; --debug shows the whole traceback)", markup=False)
    raise typer.Exit(EXIT_PLUGIN_BUG)


def friendly(fn: Callable[..., Any]) -> Callable[..., Any]:
    """Bad input becomes one line and exit status 2, never a traceback; an exception raised in a
    plugin's code prints that code's frames and exits 1; ``--debug`` shows every traceback whole."""

    @wraps(fn)
    def run(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except typer.Exit:
            raise
        except Exception as exc:
            if _STATE["debug"]:
                raise
            if isinstance(exc, PluginFailure) or blame(exc) is not None:
                _bug_in_plugin(exc)
            if isinstance(exc, LogReadError | PluginError | ValueError | FileNotFoundError):
                err.print(f"error: {exc}", markup=False)
                raise typer.Exit(EXIT_BAD_INPUT) from None
            raise

    return run


def _version(value: bool) -> None:
    if value:
        print(f"hrc-replay {__version__}")
        raise typer.Exit()


@app.callback()
def main(
    version: Annotated[
        bool, typer.Option("--version", callback=_version, is_eager=True, help="Print the version and exit.")
    ] = False,
    plugin: Annotated[
        list[str] | None,
        typer.Option(
            "--plugin",
            help="A module (dotted name or file.py) to import first, whose pipelines, metrics, scenarios... "
            "register on import (repeatable; anywhere on the line; also HRC_REPLAY_PLUGINS, ':'-separated).",
        ),
    ] = None,
    debug: Annotated[bool, typer.Option("--debug", help="Show the whole traceback of any error.")] = False,
) -> None:
    """hrc-replay: offline log replay and evaluation for human-robot collaboration research."""
    _STATE["debug"] = debug
    friendly(load_plugins)(plugin or [])


def _register(groups: list[Commands]) -> None:
    """Each group's commands on the app (a named group as a sub-command), with the error handling."""
    for group in groups:
        target = app
        if group.name:
            target = typer.Typer(help=group.help, no_args_is_help=True)
            app.add_typer(target, name=group.name)
        for name, fn in group.items:
            target.command(name)(friendly(fn))


# isort: off
from . import logs, replaying, comparing, labels, learning, bench, new  # noqa: E402
# isort: on

_register([m.commands for m in (logs, replaying, comparing, labels, learning, bench, new)])
