"""pcckit.cli: the `pcckit` command."""

from pcckit.cli.commands import main

__all__ = ["main"]
