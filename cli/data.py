"""`phypush-data`: record, convert, inspect, repair and replay push recordings."""
from __future__ import annotations

import argparse
import importlib

from phypush_cli.common import run_main

EXAMPLES = """examples:
  phypush-data record sim --n 200 --out sim/            # simulate pushes (MuJoCo)
  phypush-data inspect sim/shard-00000.mcap             # what is in a recording
  phypush-data convert sim/ --out dataset/              # versioned Parquet dataset
  phypush-data replay sim/shard-00000.mcap --push 0 --out push0.rrd
run 'phypush-data COMMAND --help' for each command's options and examples."""

# Each module exposes register(subparsers). Order = order in --help.
COMMAND_MODULES = ["record", "import_cmd", "convert", "merge", "inspect_cmd", "doctor", "replay", "calibrate", "friction",
                   "export_cmd", "demo"]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="phypush-data", description=__doc__, epilog=EXAMPLES,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    subparsers = parser.add_subparsers(title="commands", metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(f"phypush_cli.{name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"phypush_cli.{name}":
                raise
            continue  # command not built yet in this checkout
        module.register(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    return run_main("phypush-data", build_parser(), argv)


if __name__ == "__main__":
    raise SystemExit(main())
