"""`phypush-data record`: make recordings (simulated pushes, or a real-robot session)."""
from __future__ import annotations

import importlib

from phypush_cli.common import add_command

EXAMPLES = """
  phypush-data record sim --n 1000 --out sim/ --scene panda --contact contact
  phypush-data record real --robot sim --object cube15 --surface wood --mass 0.5 --mu 0.34 --pushes 3 --out logs/
"""


def register(subparsers) -> None:
    p = add_command(subparsers, "record", help="record pushes (sim or real)",
                    description="Record pushes to MCAP.", examples=EXAMPLES)
    sub = p.add_subparsers(title="sources", metavar="SOURCE")
    for name in ("record_sim", "record_real"):
        try:
            module = importlib.import_module(f"phypush_cli.{name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"phypush_cli.{name}":
                raise
            continue
        module.register(sub)
