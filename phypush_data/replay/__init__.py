"""Replay pushes: Rerun recordings (``rerun_view``, optional extra), static figures (``plots``),
and a Foxglove layout for the MCAP recordings themselves. Importing this package loads neither
Rerun nor matplotlib."""
from pathlib import Path

FOXGLOVE_LAYOUT = Path(__file__).resolve().parent / "foxglove_layout.json"

__all__ = ["FOXGLOVE_LAYOUT"]
