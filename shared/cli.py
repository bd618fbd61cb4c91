"""Common command-line plumbing for ``catheter-sim``, ``catheter-slave`` and ``catheter-master``.

Each program is a table of subcommands, name → (module path, one-line help). A subcommand
module defines ``configure(parser)`` (adds its arguments) and ``run(args) -> int``; only the
chosen one is imported, so ``--help`` and start-up stay fast. Bad input anywhere — argparse errors,
``ValueError`` or ``UsageError`` raised by a command, unreadable files — ends with exit
status 2 and one line on stderr, never a traceback.
"""
from __future__ import annotations

import argparse
import importlib
import json
import sys
from collections.abc import Mapping, Sequence
from typing import Any, NoReturn


class UsageError(ValueError):
    """Bad input from the command line; printed as one line, exit status 2."""


class _OneLineParser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:  # argparse prints usage + error; we print one line
        raise UsageError(f"{self.prog}: {message}")


def print_json(obj: Any) -> None:
    """Print one JSON document on one line (the ``--json`` output convention)."""
    print(json.dumps(obj, allow_nan=False), flush=True)


def build_parser(prog: str, description: str, commands: Mapping[str, tuple[str, str]],
                 chosen: str | None) -> argparse.ArgumentParser:
    """A parser listing every command; only ``chosen`` gets its module's arguments."""
    parser = _OneLineParser(prog=prog, description=description)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_OneLineParser)
    sub.required = True
    for name, (module, help_text) in commands.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.set_defaults(_module=module)
        if name == chosen:
            importlib.import_module(module).configure(p)
    return parser


def run_cli(
    prog: str,
    description: str,
    commands: Mapping[str, tuple[str, str]],
    argv: Sequence[str] | None = None,
    default: str | None = None,
) -> int:
    """Parse ``argv`` and run the chosen subcommand. ``default`` names the subcommand used
    when the first argument is an option rather than a command name."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if default is not None and (not argv or (argv[0].startswith("-") and argv[0] not in ("-h", "--help"))):
        argv.insert(0, default)
    try:
        parser = build_parser(prog, description, commands, argv[0] if argv else None)
        args = parser.parse_args(argv)
        return int(importlib.import_module(args._module).run(args) or 0)
    except (UsageError, ValueError, FileNotFoundError, PermissionError, IsADirectoryError) as exc:
        print(f"error: {exc}".replace("\n", " "), file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
