"""sha256 manifest of every file of a dataset, verification, and the dataset's content id.

``manifest.sha256`` uses the ``sha256sum`` text format (``<hex>  <relative path>``, sorted by path),
so ``sha256sum -c manifest.sha256`` run inside the folder checks it too. The content id is the
sha256 of the manifest's bytes: it changes exactly when any file's bytes change.
"""
from __future__ import annotations

import hashlib
import os
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Mapping

from phypush_data.dataset import paths
from phypush_data.dataset.format import INFO_PATH, MANIFEST_PATH, read_info, write_text
from phypush_data.errors import ChecksumError, DatasetError

_BLOCK_BYTES = 1 << 20
CONTENT_ID_HEX = 16


def sha256_file(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(_BLOCK_BYTES):
            h.update(block)
    return h.hexdigest()


def list_files(root: str | Path) -> list[str]:
    """Every regular file under ``root`` except the manifest itself, as sorted POSIX paths."""
    root = Path(root)
    out = []
    for dirpath, _dirs, files in os.walk(root):
        for name in files:
            rel = (Path(dirpath) / name).relative_to(root).as_posix()
            if rel != MANIFEST_PATH:
                out.append(rel)
    return sorted(out)


def _hash_many(root: Path, rels: list[str]) -> list[str]:
    workers = min(8, max(1, os.cpu_count() or 1), max(1, len(rels)))
    with ThreadPoolExecutor(workers) as pool:  # hashlib releases the GIL on large buffers
        return list(pool.map(lambda rel: sha256_file(root / rel), rels))


def build_manifest(root: str | Path, *, known: Mapping[str, str] | None = None) -> dict[str, str]:
    """Checksums of every file; ``known`` supplies checksums of files carried over unchanged
    (hard-linked from the previous version), which keeps a corrupted old file detectable."""
    root = Path(root)
    known = dict(known or {})
    rels = list_files(root)
    todo = [r for r in rels if r not in known]
    fresh = dict(zip(todo, _hash_many(root, todo)))
    return {r: known.get(r) or fresh[r] for r in rels}


def manifest_text(entries: Mapping[str, str]) -> str:
    return "".join(f"{entries[rel]}  {rel}\n" for rel in sorted(entries))


def write_manifest(root: str | Path, entries: Mapping[str, str]) -> str:
    """Write manifest.sha256 and return the dataset's content id."""
    text = manifest_text(entries)
    write_text(Path(root) / MANIFEST_PATH, text)
    return content_id_of(text)


def content_id_of(text: str) -> str:
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:CONTENT_ID_HEX]


def read_manifest(root: str | Path) -> dict[str, str]:
    """The manifest's entries; each path must pass the dataset path rule (see ``paths``)."""
    path = Path(root) / MANIFEST_PATH
    missing = DatasetError(f"{MANIFEST_PATH} is missing", path=root, hint="the dataset was not written completely")
    if paths.optional_file(root, MANIFEST_PATH, where=MANIFEST_PATH) is None:
        raise missing
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise missing from None
    except (OSError, UnicodeDecodeError) as exc:
        raise DatasetError(f"cannot read ({getattr(exc, 'strerror', None) or exc})", path=path) from None
    entries: dict[str, str] = {}
    for number, line in enumerate(text.splitlines(), 1):
        digest, sep, rel = line.partition("  ")
        if not sep or len(digest) != 64 or not rel:
            raise DatasetError(f"line {number} is not '<sha256>  <path>'", path=path)
        paths.check_entry(root, rel, where=f"{MANIFEST_PATH} line {number}")
        if rel in entries:
            raise DatasetError(f"line {number} lists {rel!r} a second time", path=path)
        entries[rel] = digest
    return entries


def content_id(root: str | Path) -> str:
    """Stable content id of a dataset: sha256 of its manifest (first 16 hex digits)."""
    path = paths.optional_file(root, MANIFEST_PATH, where=MANIFEST_PATH)  # no symlinked manifest
    try:
        if path is None:
            raise FileNotFoundError
        return content_id_of(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise DatasetError(f"{MANIFEST_PATH} is missing", path=root) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise DatasetError(f"cannot read ({getattr(exc, 'strerror', None) or exc})", path=Path(root) / MANIFEST_PATH) from None


def verify(root: str | Path) -> int:
    """Check the dataset's files against its manifest and its info.json table lists; raise a
    DatasetError (ChecksumError for content) naming the first problem. Returns the file count.

    Cheap structural checks run before any hashing: every manifest and table entry obeys the
    path rule; the folder holds only regular files and folders (no symlinks); every listed
    file exists; every table file is in the manifest; every data file in the manifest is in a
    table list; no file is present but unlisted (stray); then each sha256."""
    root = Path(root)
    entries = read_manifest(root)
    present = set(paths.walk_tree(root)) - {MANIFEST_PATH}
    tables = paths.all_table_entries(root, read_info(root))
    rels = sorted(entries)
    for rel in rels:
        if rel not in present:
            raise ChecksumError("listed in the manifest but missing", path=root / rel)
    listed: set[str] = set()
    for table, files in tables.items():
        for rel in files:
            if rel not in entries:
                raise ChecksumError(f"listed in {INFO_PATH} tables.{table}.files but not in {MANIFEST_PATH}",
                                    path=root / rel)
            listed.add(rel)
    table_dirs = tuple(d + "/" for d in paths.TABLE_DIRS.values())
    for rel in rels:
        if rel.startswith(table_dirs) and rel not in listed:
            raise ChecksumError(f"in {MANIFEST_PATH} but in no {INFO_PATH} table file list", path=root / rel)
    extra = sorted(present - set(entries))
    if extra:
        raise ChecksumError(f"not listed in {MANIFEST_PATH}", path=root / extra[0])
    for rel, digest in zip(rels, _hash_many(root, rels)):
        if digest != entries[rel]:
            raise ChecksumError(f"sha256 mismatch (manifest {entries[rel][:12]}…, file {digest[:12]}…)",
                                path=root / rel, hint="the file was changed or damaged after writing")
    return len(rels)
