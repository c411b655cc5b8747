"""The ``parnav`` command line (``docs/spec/cli.md``): parser, subcommands, exit codes.

:func:`main` is the console script's entry point (``parnav = companion.cli.main:main``).
The subcommands live by concern: ``validate``, ``simulate``, ``compare`` and ``sitl`` in
:mod:`companion.cli.main`, ``run`` and ``demo`` in :mod:`companion.cli.run`,
``campaign`` in :mod:`companion.cli.campaign`; what they share (exit codes,
:class:`BadInput`, the argparse subclass and value types) in :mod:`companion.cli.common`
and :mod:`companion.cli.args`. This is the top sub-package of ``companion``: nothing
else in the project imports it.
"""

from companion.cli.common import EXIT_BAD_INPUT, EXIT_OK, EXIT_RUNTIME, BadInput
from companion.cli.main import build_parser, main

__all__ = ["EXIT_BAD_INPUT", "EXIT_OK", "EXIT_RUNTIME", "BadInput", "build_parser", "main"]
