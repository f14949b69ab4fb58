"""sha256 manifest of every file of a dataset, verification, and the dataset's content id.

``manifest.sha256`` uses the ``sha256sum`` text format (``<hex>  <relative path>``, sorted by path),
so ``sha256sum -c manifest.sha256`` run inside the folder checks it too.

The content id (format 1.2) is the sha256 of ``meta/content.sha256``: the manifest's lines for the
data, window and stats files, plus one line for the content of ``meta/info.json`` and one per
episodes file, each hashed without provenance (info: software version, history, sources, name,
description, licence, creator, citation, and the columns' prose descriptions; episodes: the recordings' file names and sha256s and the
origin dataset ids). The generated card and croissant.json are left out (they are rendered from
the rest). So it changes when the data, labels, ids, splits or settings change, and not when the
same pushes are re-recorded with another software version, recovered, renamed or relicensed.
A 1.0/1.1 dataset (no content file) keeps its id: the sha256 of the manifest's bytes.
"""
from __future__ import annotations

import hashlib
import os
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Mapping

import io
import json

import pyarrow as pa
import pyarrow.parquet as pq

from phypush_data.dataset import paths
from phypush_data.dataset.format import (
    CARD_PATH,
    CONTENT_PATH,
    INFO_PATH,
    MANIFEST_PATH,
    dumps_json,
    read_info,
    write_text,
)
from phypush_data.errors import ChecksumError, DatasetError

_BLOCK_BYTES = 1 << 20
CONTENT_ID_HEX = 16
# rendered from info.json and stats (croissant.CROISSANT_PATH; croissant imports this module)
GENERATED_DOCS = (CARD_PATH, "croissant.json")
PROVENANCE_INFO_KEYS = frozenset({"software_version", "history", "sources", "name", "description", "license",
                                  "creator", "citation"})
PROVENANCE_EPISODE_COLUMNS = ("recording", "recording_sha256", "origin_dataset_id")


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


def _info_digest(info: dict) -> str:
    content = {k: v for k, v in info.items() if k not in PROVENANCE_INFO_KEYS}
    tables = content.get("tables")
    if isinstance(tables, dict):  # a column's prose may be reworded by a newer build: its type, unit, frame count
        content["tables"] = {
            name: {**spec, "features": {col: {k: v for k, v in f.items() if k != "description"}
                                        if isinstance(f, dict) else f for col, f in spec["features"].items()}}
            if isinstance(spec, dict) and isinstance(spec.get("features"), dict) else spec
            for name, spec in tables.items()}
    return hashlib.sha256(dumps_json(content).encode("utf-8")).hexdigest()


def _episodes_digest(path: Path) -> str:
    """sha256 of the episodes table without its provenance columns, as one Arrow IPC stream
    (schema metadata dropped, chunks combined: only the values and types count)."""
    table = pq.read_table(path)
    table = table.drop_columns([c for c in PROVENANCE_EPISODE_COLUMNS if c in table.column_names])
    table = table.replace_schema_metadata(None).combine_chunks()
    sink = io.BytesIO()
    with pa.ipc.new_stream(sink, table.schema) as writer:
        writer.write_table(table)
    return hashlib.sha256(sink.getvalue()).hexdigest()


def content_text(root: str | Path, entries: Mapping[str, str]) -> str:
    """The text of meta/content.sha256 for the dataset at ``root`` with manifest ``entries``."""
    root = Path(root)
    info = json.loads((root / INFO_PATH).read_text(encoding="utf-8"))
    episode_files = set(info.get("tables", {}).get("episodes", {}).get("files", []))
    lines = {}
    for rel, digest in entries.items():
        if rel in (CONTENT_PATH, MANIFEST_PATH) or rel in GENERATED_DOCS:
            continue
        if rel == INFO_PATH:
            lines[f"{rel}#content"] = _info_digest(info)
        elif rel in episode_files:
            lines[f"{rel}#content"] = _episodes_digest(root / rel)
        else:
            lines[rel] = digest
    return manifest_text(lines)


def write_content_and_manifest(root: str | Path, entries: Mapping[str, str]) -> str:
    """Write meta/content.sha256, then manifest.sha256 (listing it); return the content id."""
    text = content_text(root, entries)
    write_text(Path(root) / CONTENT_PATH, text)
    write_manifest(root, {**entries, CONTENT_PATH: hashlib.sha256(text.encode("utf-8")).hexdigest()})
    return content_id_of(text)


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
        text = path.read_text(encoding="utf-8")
        if f"  {CONTENT_PATH}\n" not in text:
            return content_id_of(text)  # format 1.0/1.1: the manifest's hash
        content = paths.optional_file(root, CONTENT_PATH, where=CONTENT_PATH)
        if content is None:
            raise DatasetError(f"{CONTENT_PATH} is listed in {MANIFEST_PATH} but missing", path=root)
        return content_id_of(content.read_text(encoding="utf-8"))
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
    if CONTENT_PATH in entries and (root / CONTENT_PATH).read_text(encoding="utf-8") != content_text(root, entries):
        raise ChecksumError("does not match the dataset's files (the content id would be wrong)",
                            path=root / CONTENT_PATH, hint="the dataset was edited after writing; re-convert it")
    return len(rels)
