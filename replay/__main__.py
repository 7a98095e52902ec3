"""``python -m replay`` runs the command line."""

from .cli import app

app(prog_name="replay")
