"""Which recordings a path names: the one obvious expansion of files and folders of ``.mcap`` files."""
from __future__ import annotations

from pathlib import Path
from typing import Iterable

from phypush_data.errors import InputError

RECORDING_SUFFIX = ".mcap"


def find_recordings(inputs: Iterable[str | Path]) -> list[Path]:
    """Files as given, folders expanded to their ``*.mcap`` files (recursively, sorted)."""
    out: list[Path] = []
    for item in inputs:
        path = Path(item)
        if path.is_dir():
            found = sorted(p for p in path.rglob(f"*{RECORDING_SUFFIX}") if p.is_file())
            if not found:
                raise InputError(f"no {RECORDING_SUFFIX} files in this folder", path=path)
            out.extend(found)
        elif path.exists():
            out.append(path)
        else:
            raise InputError("no such file or folder", path=path)
    seen: set[Path] = set()
    unique = []
    for p in out:
        key = p.resolve()
        if key not in seen:
            seen.add(key)
            unique.append(p)
    return unique
