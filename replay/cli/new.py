"""``replay new``: skeletons of plugins a user starts from."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from .common import Commands, err

commands = Commands("new", "Write the skeleton of a plugin of one's own, with a test beside it.")


@commands.command("pipeline")
def new_pipeline(
    name: Annotated[str, typer.Argument(help="The file's name without .py (letters, digits, _).")],
    out: Annotated[Path, typer.Option(help="The folder to write NAME.py and test_NAME.py into.")] = Path("."),
) -> None:
    """Write NAME.py (an intent model, a controller and the factory `make`) and test_NAME.py beside it."""
    from ..scaffold import write_pipeline

    module, test = write_pipeline(name, out)
    err.print(f"wrote {module} and {test}", markup=False)
    err.print(
        f"next: python -m pytest {test}; replay run LOG -p {module}:make --out out/{name}", markup=False
    )
