"""Atomic, exclusive replacement of a dataset folder.

A new version is built in a hidden temp folder beside the target (same file system), then
renamed into place. A process killed at any moment leaves either the old dataset or the new one,
never a mix: a stale temp folder is removed by the next run, and a target renamed away but not
yet replaced (a kill between the two renames) is restored. A lock file beside the target keeps
two writers apart.
"""
from __future__ import annotations

import fcntl
import os
import shutil
import uuid
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from phypush_data.dataset.format import INFO_PATH
from phypush_data.dataset.paths import confined_file
from phypush_data.errors import DatasetError

_TMP, _OLD = ".tmp-", ".old-"


def _siblings(target: Path, kind: str) -> list[Path]:
    return sorted(target.parent.glob(f".{target.name}{kind}*"))


def recover(target: Path) -> None:
    """Undo what a killed writer left beside ``target`` (call only while holding the lock)."""
    olds = _siblings(target, _OLD)
    if olds and not target.exists():
        os.rename(olds[-1], target)  # the previous, complete version
        olds = olds[:-1]
    for path in [*olds, *_siblings(target, _TMP)]:
        shutil.rmtree(path, ignore_errors=True)


def _check_target(target: Path) -> None:
    if target.exists() and not target.is_dir():
        raise DatasetError("exists and is not a folder", path=target, hint="choose another --out")
    if target.is_dir() and any(target.iterdir()) and not (target / INFO_PATH).is_file():
        raise DatasetError("exists, is not empty and is not a PhyPush dataset; refusing to replace it",
                           path=target, hint="choose a new or empty --out folder")


@contextmanager
def locked(target: str | Path) -> Iterator[Path]:
    """Hold the writer lock of ``target`` (and clean up after a killed writer)."""
    target = Path(target).absolute()
    target.parent.mkdir(parents=True, exist_ok=True)
    lock_path = target.parent / f".{target.name}.lock"
    with open(lock_path, "a+") as lock:
        try:
            fcntl.flock(lock.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise DatasetError("another process is writing this dataset", path=target,
                               hint=f"wait for it to finish (lock file {lock_path.name})") from None
        try:
            recover(target)
            yield target
        finally:
            fcntl.flock(lock.fileno(), fcntl.LOCK_UN)


class Staging:
    """The temp folder of a version being built (``path``); ``cancel()`` drops it on exit."""

    def __init__(self, path: Path):
        self.path = path
        self.cancelled = False

    def cancel(self) -> None:
        self.cancelled = True


@contextmanager
def staged(target: Path) -> Iterator[Staging]:
    """Yield a Staging with an empty temp folder beside ``target``; on normal exit the folder
    replaces ``target`` (unless cancelled).

    Call inside ``locked(target)``. An exception removes the temp folder and leaves ``target``
    untouched."""
    _check_target(target)
    tmp = target.parent / f".{target.name}{_TMP}{os.getpid()}-{uuid.uuid4().hex[:8]}"
    tmp.mkdir()
    stage = Staging(tmp)
    try:
        yield stage
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if stage.cancelled:
        shutil.rmtree(tmp, ignore_errors=True)
    else:
        publish(tmp, target)


def publish(tmp: Path, target: Path) -> None:
    _fsync_dir(tmp)
    if target.exists():
        old = target.parent / f".{target.name}{_OLD}{os.getpid()}-{uuid.uuid4().hex[:8]}"
        os.rename(target, old)
        os.rename(tmp, target)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.rename(tmp, target)
    _fsync_dir(target.parent)


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:  # pragma: no cover - platforms without directory fds
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover
        pass
    finally:
        os.close(fd)


def link_or_copy(src_root: Path, rel: str, dst: Path, *, where: str) -> None:
    """Hard-link the listed file ``rel`` of the dataset ``src_root`` to ``dst`` (files are never
    modified in place), copying if linking fails. ``rel`` must pass the dataset path rule and be a
    regular file reached without symlinks (``paths.confined_file``); ``dst`` must be new. So
    neither a symlink nor a file from outside the source dataset is ever carried over."""
    src = confined_file(src_root, rel, where=where)
    dst.parent.mkdir(parents=True, exist_ok=True)
    try:
        # follow_symlinks=False: plain link(2) on Linux would hard-link a symlink itself
        os.link(src, dst, follow_symlinks=False)
    except FileExistsError:
        raise DatasetError(f"{where} entry {rel!r} would overwrite a file already copied", path=src_root) from None
    except OSError:
        shutil.copyfile(src, dst, follow_symlinks=False)
        shutil.copystat(src, dst, follow_symlinks=False)
