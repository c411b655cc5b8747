"""What every ``parnav`` subcommand shares: exit codes, bad-input reporting, the parser.

Exit status (``docs/spec/cli.md``): 0 done, 2 bad input (one line per problem on stderr,
no traceback), 1 runtime failure.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from typing import NoReturn

__all__ = ["EXIT_BAD_INPUT", "EXIT_OK", "EXIT_RUNTIME", "BadInput", "Parser"]

EXIT_OK, EXIT_RUNTIME, EXIT_BAD_INPUT = 0, 1, 2


class BadInput(Exception):
    """Reported as one line per problem on stderr, exit 2."""

    def __init__(self, lines: Sequence[str]) -> None:
        super().__init__("\n".join(lines))
        self.lines = list(lines)


class Parser(argparse.ArgumentParser):
    """argparse with exit 2 and a ``parnav: error:`` line for a bad flag."""

    def error(self, message: str) -> NoReturn:  # argparse's own exit code is 2 as well
        self.print_usage(sys.stderr)
        print(f"parnav: error: {message}", file=sys.stderr)
        raise SystemExit(EXIT_BAD_INPUT)
