"""Shared pieces of the command-line front ends: parser style and the error-to-exit-code rule."""
from __future__ import annotations

import argparse
import json
import sys
from typing import Callable

from phypush_data.errors import PhyPushError

EXIT_OK, EXIT_PROBLEMS, EXIT_ERROR, EXIT_INTERRUPTED = 0, 1, 2, 130


def add_command(subparsers, name: str, *, help: str, description: str, examples: str) -> argparse.ArgumentParser:
    """A subcommand whose --help shows a description and examples."""
    return subparsers.add_parser(name, help=help, description=description,
                                 epilog="examples:\n" + examples.strip("\n"),
                                 formatter_class=argparse.RawDescriptionHelpFormatter)


def print_json(data) -> None:
    print(json.dumps(data, indent=2, default=str))


def run_main(prog: str, parser: argparse.ArgumentParser, argv: list[str] | None) -> int:
    """Parse, dispatch to ``args.func``, and turn toolkit errors into one line and exit code 2."""
    args = parser.parse_args(argv)
    func: Callable | None = getattr(args, "func", None)
    if func is None:
        parser.print_help(sys.stderr)
        return EXIT_ERROR
    try:
        return int(func(args) or 0)
    except PhyPushError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return EXIT_ERROR
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
