"""Path confinement: the one rule for which files a dataset may name.

A dataset from another lab is untrusted input. Every file it names (the table file lists in
``meta/info.json`` and the entries of ``manifest.sha256``) must be a relative POSIX path to a
regular file inside the dataset folder: not absolute, no ``..`` or ``.`` components, no
backslashes, drive letters or control characters, and no symlink anywhere along the way.
Readers (``open_dataset``, ``verify``) and writers (convert's append, ``merge``) call these checks
before they touch a file, so a hostile list can neither make a reader return another dataset's
rows nor make a writer create, link or overwrite anything outside the folder.
"""
from __future__ import annotations

import os
import stat
from pathlib import Path
from typing import Any

from phypush_data.errors import DatasetError

INFO_WHERE = "meta/info.json"
# Where each table's files live (format 1.x layout; a new layout is a MAJOR change).
TABLE_DIRS = {"episodes": "meta/episodes", "samples": "data", "windows": "windows"}
TABLE_SUFFIX = ".parquet"
_RULE = "a listed file must be a relative path inside the dataset"


def entry_problem(rel: Any) -> str | None:
    """Why ``rel`` is not an acceptable dataset-relative path (lexical check only), or None."""
    if not isinstance(rel, str):
        return f"is a {type(rel).__name__}, not a path string"
    if not rel:
        return "is empty"
    if any(ord(ch) < 32 or ord(ch) == 127 for ch in rel):
        return "contains a control character"
    if "\\" in rel:
        return "contains a backslash"
    if rel.startswith("/"):
        return "is an absolute path"
    if len(rel) >= 2 and rel[1] == ":" and rel[0].isascii() and rel[0].isalpha():
        return "starts with a drive letter"
    parts = rel.split("/")
    if ".." in parts:
        return "has a '..' component"
    if "." in parts or "" in parts:
        return "has an empty or '.' component"
    return None


def check_entry(root: str | Path, rel: Any, *, where: str) -> str:
    """``rel`` if it is lexically confined; else DatasetError naming the dataset and the entry."""
    problem = entry_problem(rel)
    if problem is not None:
        raise DatasetError(f"{where} entry {rel!r} {problem}; {_RULE}", path=root)
    return rel


def _walk_components(root: Path, rel: str, *, where: str) -> os.stat_result | None:
    """lstat every component of ``root/rel``; None if one is missing. A symlink or a non-folder
    on the way raises: the kernel would otherwise follow it out of the dataset."""
    parts = rel.split("/")
    current = root
    st = None
    for k, name in enumerate(parts):
        current = current / name
        try:
            st = os.lstat(current)
        except FileNotFoundError:
            return None
        except OSError as exc:
            raise DatasetError(f"{where} entry {rel!r} cannot be examined ({exc.strerror or exc})", path=root) from None
        so_far = "/".join(parts[: k + 1])
        if stat.S_ISLNK(st.st_mode):
            raise DatasetError(f"{where} entry {rel!r} goes through a symlink ({so_far}); {_RULE}, with no symlinks",
                               path=root)
        if k < len(parts) - 1 and not stat.S_ISDIR(st.st_mode):
            return None  # "a/b" where "a" is a file: the listed file does not exist
    return st


def confined_file(root: str | Path, rel: Any, *, where: str = INFO_WHERE) -> Path:
    """The path of the listed file ``rel`` under ``root``, after checking it is confined, exists
    and is a regular file reached without symlinks."""
    root = Path(root)
    check_entry(root, rel, where=where)
    st = _walk_components(root, rel, where=where)
    path = root / rel
    if st is None:
        raise DatasetError(f"listed in {where} but missing", path=path)
    if not stat.S_ISREG(st.st_mode):
        raise DatasetError(f"{where} entry {rel!r} is not a regular file", path=root)
    # defence in depth: with no '..' and no symlink this always holds; keep it so a future
    # relaxation of the lexical rule cannot silently escape
    if not path.resolve().is_relative_to(root.resolve()):
        raise DatasetError(f"{where} entry {rel!r} resolves outside the dataset; {_RULE}", path=root)
    return path


def optional_file(root: str | Path, rel: str, *, where: str) -> Path | None:
    """Like ``confined_file`` for the dataset's own fixed files (info.json, the manifest): None
    when missing, so the caller keeps its own "not a dataset" message."""
    root = Path(root)
    st = _walk_components(root, rel, where=where)
    if st is None:
        return None
    if not stat.S_ISREG(st.st_mode):
        raise DatasetError(f"{rel} is not a regular file", path=root)
    return root / rel


def table_entries(root: str | Path, info: dict[str, Any], table: str) -> list[str]:
    """The file list of ``table`` in info.json, each entry lexically confined to the table's own
    folder and ending in .parquet (no file system access)."""
    tables = info.get("tables") if isinstance(info, dict) else None
    entry = tables.get(table) if isinstance(tables, dict) else None
    files = entry.get("files") if isinstance(entry, dict) else None
    if not isinstance(files, list):
        raise DatasetError(f"{INFO_WHERE} has no file list for table {table!r}", path=root)
    where = f"{INFO_WHERE} tables.{table}.files"
    prefix = TABLE_DIRS[table] + "/"
    for rel in files:
        check_entry(root, rel, where=where)
        if not rel.startswith(prefix) or not rel.endswith(TABLE_SUFFIX):
            raise DatasetError(f"{where} entry {rel!r} is not a {TABLE_SUFFIX} file under {prefix}", path=root)
    return list(files)


def all_table_entries(root: str | Path, info: dict[str, Any]) -> dict[str, list[str]]:
    """Every table's file list (lexical checks), refusing a file listed twice: it would be read
    (and its rows counted) twice."""
    out = {table: table_entries(root, info, table) for table in TABLE_DIRS}
    seen: set[str] = set()
    for table, files in out.items():
        for rel in files:
            if rel in seen:
                raise DatasetError(f"{INFO_WHERE} lists {rel!r} more than once", path=root)
            seen.add(rel)
    return out


def table_files(root: str | Path, info: dict[str, Any], table: str) -> list[Path]:
    """The confined, existing, regular files of ``table`` (see ``confined_file``)."""
    where = f"{INFO_WHERE} tables.{table}.files"
    return [confined_file(root, rel, where=where) for rel in table_entries(root, info, table)]


def check_tables(root: str | Path, info: dict[str, Any]) -> None:
    """Every file every table lists is confined, exists and is a regular file."""
    for table, files in all_table_entries(root, info).items():
        where = f"{INFO_WHERE} tables.{table}.files"
        for rel in files:
            confined_file(root, rel, where=where)


def walk_tree(root: str | Path) -> list[str]:
    """Every regular file under ``root`` as sorted POSIX paths; a symlink, a special file (fifo,
    socket, device) or a name that breaks the path rule anywhere in the tree raises."""
    root = Path(root)
    out: list[str] = []
    stack = [""]
    while stack:
        prefix = stack.pop()
        try:
            entries = list(os.scandir(root / prefix if prefix else root))
        except OSError as exc:
            raise DatasetError(f"cannot list folder {prefix or '.'!r} ({exc.strerror or exc})", path=root) from None
        for entry in entries:
            rel = f"{prefix}/{entry.name}" if prefix else entry.name
            if entry_problem(rel) is not None:
                raise DatasetError(f"file name {rel!r} {entry_problem(rel)}", path=root)
            if entry.is_symlink():
                raise DatasetError(f"{rel!r} is a symlink; a dataset may hold only regular files and folders",
                                   path=root)
            if entry.is_dir(follow_symlinks=False):
                stack.append(rel)
            elif entry.is_file(follow_symlinks=False):
                out.append(rel)
            else:
                raise DatasetError(f"{rel!r} is not a regular file or folder", path=root)
    return sorted(out)
