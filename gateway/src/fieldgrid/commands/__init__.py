"""The subcommands of ``fieldgrid``: every argparse option and the glue from options to objects.

One module per subcommand (``register(subparsers)``, see :mod:`fieldgrid.cli`); option groups
that several share live in the ``*_options`` modules, the wiring of parsed options to the
sensor simulators in :mod:`fieldgrid.commands.sensors`. The library packages
(:mod:`fieldgrid.protocol`, :mod:`fieldgrid.sim`, :mod:`fieldgrid.operator`) know nothing of
argparse and never import this package.

A subcommand module imports nothing heavy at module level: its options are added, and their
modules imported, only when the subcommand is parsed or its help shown
(:class:`CommandParser`), and what the subcommand runs is imported by its run function. So
``fieldgrid --help`` loads only the command modules (gateway/tests/test_layout.py).
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
from typing import Any


class CommandParser(argparse.ArgumentParser):
    """A subcommand's parser that adds its arguments when it is first used.

    ``defer_arguments(add)`` registers ``add(parser)``; it runs before the first parse or
    help of this subcommand, not when the top-level parser is built.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        """As :class:`argparse.ArgumentParser`."""
        super().__init__(*args, **kwargs)
        self._pending: Callable[[CommandParser], None] | None = None

    def defer_arguments(self, add: Callable[[CommandParser], None]) -> None:
        """Add the arguments with ``add(self)`` when this parser is first used."""
        self._pending = add

    def _add_pending(self) -> None:
        if self._pending is not None:
            add, self._pending = self._pending, None
            add(self)

    def parse_known_args(  # type: ignore[override]  # argparse's overloads, one signature here
        self, args: Sequence[str] | None = None, namespace: Any = None
    ) -> tuple[Any, list[str]]:
        """Add the deferred arguments, then parse."""
        self._add_pending()
        return super().parse_known_args(args, namespace)

    def format_usage(self) -> str:
        """Add the deferred arguments, then format."""
        self._add_pending()
        return super().format_usage()

    def format_help(self) -> str:
        """Add the deferred arguments, then format."""
        self._add_pending()
        return super().format_help()
