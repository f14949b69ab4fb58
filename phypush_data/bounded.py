"""Reading small files that another lab may have written, with a size cap.

Metadata (info.json, manifests, profiles, CSV logs) is tiny in every genuine file, so a file far
larger than that is refused in one line before it is read, instead of filling the memory.
"""
from __future__ import annotations

import os
from pathlib import Path

from phypush_data.errors import InputError, PhyPushError

MIB = 1 << 20


def read_bytes_capped(path: str | Path, max_bytes: int, *, what: str,
                      error: type[PhyPushError] = InputError) -> bytes:
    """The bytes of ``path``, or ``error`` naming it when it holds more than ``max_bytes``."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            size = os.fstat(f.fileno()).st_size
            if size > max_bytes:
                raise error(f"{what} is {size / MIB:.1f} MiB, more than the {max_bytes / MIB:g} MiB such a "
                            "file ever needs; refusing to read it", path=path)
            data = f.read(max_bytes + 1)
    except OSError as exc:
        raise error(f"cannot read {what} ({exc.strerror or exc})", path=path) from None
    if len(data) > max_bytes:  # grew while being read
        raise error(f"{what} is larger than {max_bytes / MIB:g} MiB; refusing to read it", path=path)
    return data


def read_text_capped(path: str | Path, max_bytes: int, *, what: str,
                     error: type[PhyPushError] = InputError) -> str:
    data = read_bytes_capped(path, max_bytes, what=what, error=error)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{what} is not UTF-8 text (byte {exc.start})", path=path) from None
