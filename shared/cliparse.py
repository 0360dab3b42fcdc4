"""The command lines' argument parser: a misuse is one line naming the fix, never a usage dump."""

from __future__ import annotations

import argparse
from typing import NoReturn

from shared.errors import UsageError


class Parser(argparse.ArgumentParser):
    """``argparse`` whose errors raise :class:`~shared.errors.UsageError` (``what; see PROG --help``),
    which the ``tandem`` command prints as one line with exit code 2. Its subcommands' parsers are of
    the same class."""

    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", argparse.RawDescriptionHelpFormatter)
        super().__init__(*args, **kwargs)
        self.register("action", "parsers", _SubParsers)

    def error(self, message: str) -> NoReturn:
        raise UsageError(f"{message} (see {self.prog} --help)")


class _SubParsers(argparse._SubParsersAction):
    def __init__(self, *args, **kwargs):
        kwargs["parser_class"] = Parser
        super().__init__(*args, **kwargs)


def speed_arg(text: str) -> float:
    """``--speed``: a factor over real time, or ``max`` (0: no limit)."""
    if text == "max":
        return 0.0
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: a factor over real time (2, 0.5) or max") from None
    if not value > 0 or value != value or value == float("inf"):
        raise argparse.ArgumentTypeError(f"{text!r}: a factor over real time must be positive and finite")
    return value
