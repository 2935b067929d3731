"""``python -m oscadapt`` runs the command line."""

from .cli import run

run()
