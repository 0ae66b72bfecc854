"""The ``chatter`` command line: parse arguments, call one library function, map errors.

Each subcommand lives in its own module under :mod:`studies.commands` and is discovered
there, so adding a command never touches this file. A command module defines:

``NAME``
    the subcommand name;
``HELP``
    a one-line description;
``add_arguments(parser)``
    adds its flags to an :class:`argparse.ArgumentParser`;
``run(args) -> int``
    does the work and returns the exit status.

No science lives here. Errors the platform raises on purpose (:class:`chatter.ChatterError`)
and usage errors print one line on stderr and exit with status 2; so do the errors of the
machine around a command (a file or folder that cannot be read or written, a read-only
study, a full disk, memory exhausted), named with the path. A traceback appears only with
``--debug``.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import pkgutil
import sys
from collections.abc import Sequence

from chatter import ChatterError, __version__

EXIT_USAGE = 2
MAX_SEED = 2**32 - 1


class _OneLineParser(argparse.ArgumentParser):
    """An ArgumentParser whose usage errors are one line and exit status 2."""

    def error(self, message: str) -> None:  # noqa: D401 - argparse API
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


def _command_modules() -> list:
    import studies.commands as pkg

    names = sorted(m.name for m in pkgutil.iter_modules(pkg.__path__) if not m.name.startswith("_"))
    return [importlib.import_module(f"studies.commands.{name}") for name in names]


def build_parser() -> argparse.ArgumentParser:
    """The full parser with every discovered subcommand."""
    parser = _OneLineParser(
        prog="chatter",
        description="Wiper-blade chatter: FE complex eigenvalue analysis, sweeps, surrogates, "
        "sensitivity, design proposals and model-vs-measurement reconciliation.",
    )
    parser.add_argument("--version", action="version", version=f"chatter {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_OneLineParser)
    for module in _command_modules():
        p = sub.add_parser(module.NAME, help=module.HELP, description=module.HELP)
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``chatter`` console script; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help(sys.stderr)
        return EXIT_USAGE
    level = logging.WARNING - 10 * min(args.verbose, 2)
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    seed = getattr(args, "seed", None)
    if isinstance(seed, int) and not 0 <= seed <= MAX_SEED:
        return _fail(args, f"--seed: expected an integer 0..{MAX_SEED}, got {seed}")
    try:
        return int(args._run(args) or 0)
    except ChatterError as exc:
        if args.debug:
            raise
        return _fail(args, str(exc))
    except OSError as exc:
        if args.debug:
            raise
        where = f"{exc.filename}: " if exc.filename else ""
        reason = exc.strerror or str(exc) or type(exc).__name__
        hint = " (is the folder read-only?)" if isinstance(exc, PermissionError) else ""
        return _fail(args, f"{where}{reason}{hint}")
    except MemoryError:
        if args.debug:
            raise
        return _fail(args, "out of memory; ask for fewer points or a smaller problem")
    except KeyboardInterrupt:
        print(f"chatter {args.command}: interrupted", file=sys.stderr)
        return 130


def _fail(args: argparse.Namespace, message: str) -> int:
    msg = " ".join(message.split())
    print(f"chatter {args.command}: error: {msg}", file=sys.stderr)
    return EXIT_USAGE


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
