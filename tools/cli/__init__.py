"""The ``formation`` command line: ``formation --help`` lists every subcommand."""

from formation.tools.cli.main import UsageError, main

__all__ = ["UsageError", "main"]
