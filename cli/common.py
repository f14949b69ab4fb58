"""Shared pieces of the command-line front ends: parser style and the error-to-exit-code rule."""
from __future__ import annotations

import argparse
import json
import os
import sys
from typing import Callable

from phypush_data.errors import PhyPushError

EXIT_OK, EXIT_PROBLEMS, EXIT_ERROR, EXIT_INTERRUPTED = 0, 1, 2, 130


def add_command(subparsers, name: str, *, help: str, description: str, examples: str) -> argparse.ArgumentParser:
    """A subcommand whose --help shows a description and examples."""
    return subparsers.add_parser(name, help=help, description=description,
                                 epilog="examples:\n" + examples.strip("\n"),
                                 formatter_class=argparse.RawDescriptionHelpFormatter)


def fmt(x, digits: int = 3) -> str:
    """A number for a one-line summary, "-" when missing."""
    return "-" if x is None else f"{x:.{digits}f}"


def print_json(data) -> None:
    print(json.dumps(data, indent=2, default=str))


def _int_at_least(low: int, what: str) -> Callable[[str], int]:
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"{value} is not {what}")
        return value
    parse.__name__ = what.replace(" ", "_")  # argparse names the type in its messages
    return parse


positive_int = _int_at_least(1, "a positive whole number (1 or more)")
non_negative_int = _int_at_least(0, "a whole number of 0 or more")


def progress_bar(*, total: int | float | None, desc: str, enabled: bool = True, **kwargs):
    """A tqdm bar on stderr, shown only on a terminal: a log file gets no thousands of ``\r`` updates."""
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, file=sys.stderr, dynamic_ncols=True,
                disable=not (enabled and sys.stderr.isatty()), **kwargs)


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
    except BrokenPipeError:
        # The reader (`| head`) went away: not an error of ours. Point stdout at /dev/null so the
        # interpreter's final flush does not raise a second time.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return EXIT_OK
