"""An output folder named by a local path or a URI, read and written through ``pyarrow.fs``.

``OutputFolder("sim/")`` is a local folder (made absolute, so a worker on another machine opens
the same path: it must be a filesystem mounted there too); ``OutputFolder("s3://bucket/sim")``
(or ``gs://``, ``hdfs://``, ``file://``, …: whatever ``pyarrow.fs.FileSystem.from_uri`` opens) is
reached by every process through its own filesystem object. Pickling keeps only the location, so a
Ray task re-opens the filesystem where it runs (with that machine's credentials). A filesystem
that no URI alone can describe (a custom endpoint, an fsspec one, a sub-tree) can be served for a
scheme of its own with ``register_filesystem``; a folder on it carries the filesystem object into
worker processes and Ray tasks when pickled.

A file appears whole or not at all: it is made under a unique temporary name beside its target
(``NAME.<random>.tmp``) and moved into place, a rename on a local or shared filesystem. Where a
filesystem cannot move (some object stores), the object is uploaded under its own name, which such
stores publish only when the upload completes.
"""
from __future__ import annotations

import os
import secrets
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Iterator

from phypush_data.errors import InputError

TEMP_SUFFIX = ".tmp"
_COPY_BLOCK_BYTES = 1 << 20
_REGISTERED: dict = {}  # scheme -> pyarrow FileSystem (register_filesystem)


def register_filesystem(scheme: str, filesystem) -> None:
    """Serve ``SCHEME://PATH`` from the pyarrow ``filesystem`` (PATH as its path) in this process.

    For filesystems ``pyarrow.fs.FileSystem.from_uri`` cannot build from a URI alone: an
    ``S3FileSystem`` with a custom endpoint or role, ``PyFileSystem(FSSpecHandler(...))`` over an
    fsspec one, a ``SubTreeFileSystem``. A folder on such a URI pickles the filesystem object with
    it (so it must pickle, and what it holds, credentials included, travels into the tasks)."""
    if not is_uri(f"{scheme}://x"):
        raise InputError(f"not a URI scheme: {scheme!r}")
    _REGISTERED[scheme.lower()] = filesystem


def unregister_filesystem(scheme: str) -> None:
    _REGISTERED.pop(scheme.lower(), None)


def open_uri(uri: str, filesystem=None):
    """``(filesystem, path)`` of a URI: ``filesystem`` or the scheme's registered one, else pyarrow's
    ``FileSystem.from_uri``; one line when it cannot be opened (unknown scheme, bad URI, …)."""
    scheme, _, rest = uri.partition("://")
    filesystem = filesystem if filesystem is not None else _REGISTERED.get(scheme.lower())
    if filesystem is not None:
        return filesystem, rest.rstrip("/")
    from pyarrow import fs

    try:
        return fs.FileSystem.from_uri(uri)
    except Exception as exc:  # pyarrow's errors for an unknown scheme, bad credentials, …
        raise InputError(f"{uri}: cannot open ({_brief(exc)})") from None


def is_uri(text: str) -> bool:
    """``scheme://…`` (a Windows drive ``C:\\`` or a plain path is not one)."""
    head, sep, _ = text.partition("://")
    return bool(sep) and len(head) > 1 and head.replace("+", "").replace("-", "").isalnum()


def _temp_name(name: str) -> str:
    return f"{name}.{secrets.token_hex(6)}{TEMP_SUFFIX}"


class OutputFolder:
    """A folder on a local path or behind a URI (see the module doc)."""

    def __init__(self, location: str | Path):
        text = str(location)
        self.local_path: Path | None = None
        if not is_uri(text):
            self.local_path = Path(text).expanduser().resolve()
            self.uri = str(self.local_path)
        elif text.startswith("file://"):
            self.local_path = Path(text[len("file://"):]).resolve()
            self.uri = str(self.local_path)
        else:
            self.uri = text.rstrip("/")
        # a registered filesystem travels with the folder; any other is re-opened from the URI
        self._carried = None if self.local_path is not None else _REGISTERED.get(self.uri.partition("://")[0].lower())
        self._opened = None  # (filesystem, root), opened on first use in each process

    def __getstate__(self) -> dict:
        return {"uri": self.uri, "local_path": self.local_path, "filesystem": self._carried}

    def __setstate__(self, state: dict) -> None:
        self.uri, self.local_path, self._opened = state["uri"], state["local_path"], None
        self._carried = state.get("filesystem")

    @property
    def display(self) -> str:
        """The location without a URI's query (``?endpoint_override=…``), for messages and reports."""
        return self.uri.partition("?")[0]

    @property
    def name(self) -> str:
        return self.display.rstrip("/").rsplit("/", 1)[-1]

    def __repr__(self) -> str:
        return f"OutputFolder({self.uri!r})"

    @property
    def _fs(self):
        if self._opened is None:
            self._opened = open_uri(self.uri, self._carried)
        return self._opened

    def _path(self, name: str) -> str:
        """The filesystem path of ``name`` (a ``/``-separated path under the folder; "" is the folder)."""
        _, root = self._fs
        if not name:
            return root
        return f"{root.rstrip('/')}/{name}" if root else name

    def info(self, name: str = ""):
        """pyarrow's ``FileInfo`` of ``name`` (``.type``: ``NotFound``, ``File``, ``Directory``; ``.size``)."""
        filesystem, _ = self._fs
        return filesystem.get_file_info(self._path(name))

    def walk(self, name: str = "") -> list[tuple[str, int]]:
        """``(path under name, size in bytes)`` of every file below ``name``, recursively, in
        ``sorted(pathlib.Path)`` order (by path components, as a local folder's ``rglob``)."""
        from pyarrow import fs

        filesystem, _ = self._fs
        base = self._path(name)
        infos = filesystem.get_file_info(fs.FileSelector(base, recursive=True, allow_not_found=True))
        prefix = base.strip("/") + "/" if base.strip("/") else ""
        found = []
        for info in infos:
            # some filesystems (fsspec's) answer "/bucket/x" for "bucket": compare without the slashes
            path = info.path.strip("/")
            if info.type == fs.FileType.File and path.startswith(prefix):
                found.append((path[len(prefix):], int(info.size)))
        return sorted(found, key=lambda item: item[0].split("/"))

    def open_input(self, name: str = ""):
        """A binary stream reading the file ``name``."""
        filesystem, _ = self._fs
        return filesystem.open_input_stream(self._path(name))

    def create(self) -> None:
        """Create the folder (and its parents); one line when it cannot be a folder."""
        from pyarrow import fs

        filesystem, root = self._fs
        try:
            kind = filesystem.get_file_info(root).type
            if kind == fs.FileType.File:
                raise InputError(f"{self.uri}: exists and is not a folder", hint="choose a folder for --out")
            if kind == fs.FileType.NotFound:
                filesystem.create_dir(root, recursive=True)
        except OSError as exc:
            raise InputError(f"{self.uri}: cannot create the output folder ({_brief(exc)})") from None

    def names(self) -> list[str]:
        """Names of the files directly in the folder (sorted; none when it does not exist)."""
        from pyarrow import fs

        filesystem, root = self._fs
        infos = filesystem.get_file_info(fs.FileSelector(root, allow_not_found=True))
        return sorted(i.base_name for i in infos if i.type == fs.FileType.File)

    def is_file(self, name: str) -> bool:
        from pyarrow import fs

        filesystem, _ = self._fs
        return filesystem.get_file_info(self._path(name)).type == fs.FileType.File

    def read_bytes(self, name: str) -> bytes:
        with self.open_input(name) as f:
            return f.read()

    def delete(self, name: str) -> None:
        """Delete a file; a file already gone is fine."""
        filesystem, _ = self._fs
        try:
            filesystem.delete_file(self._path(name))
        except FileNotFoundError:
            pass

    def delete_temporaries(self, prefix: str) -> None:
        """Delete every ``prefix…tmp`` file: left by a writer that died (call it while no writer runs)."""
        for name in self.names():
            if name.startswith(prefix) and name.endswith(TEMP_SUFFIX):
                self.delete(name)

    def write_bytes(self, name: str, data: bytes) -> None:
        self.put(name, lambda path: path.write_bytes(data))

    def put(self, name: str, make: Callable[[Path], None]) -> None:
        """``make(path)`` writes a file at a local path; it then appears as ``name``, whole."""
        if self.local_path is not None:
            tmp = new_local_temp(self.local_path / name)
            try:
                make(tmp)
                os.replace(tmp, self.local_path / name)
            finally:
                tmp.unlink(missing_ok=True)  # only left when ``make`` failed
            return
        with tempfile.TemporaryDirectory(prefix="phypush-put-") as scratch:
            local = Path(scratch) / name
            make(local)
            self._upload(local, name)

    def _upload(self, local: Path, name: str) -> None:
        filesystem, _ = self._fs
        tmp = self._path(_temp_name(name))
        with open(local, "rb") as src, filesystem.open_output_stream(tmp) as dst:
            shutil.copyfileobj(src, dst, _COPY_BLOCK_BYTES)
        try:
            filesystem.move(tmp, self._path(name))
        except NotImplementedError:  # an object store without moves: its uploads are atomic
            filesystem.delete_file(tmp)
            with open(local, "rb") as src, filesystem.open_output_stream(self._path(name)) as dst:
                shutil.copyfileobj(src, dst, _COPY_BLOCK_BYTES)

    def upload_tree(self, local_root: Path, *, last: tuple[str, ...] = ()) -> None:
        """Copy the local folder ``local_root`` into this folder (``pyarrow.fs.copy_files``), the
        files named in ``last`` afterwards, one by one in that order, each appearing whole: a
        reader that waits for the last one never sees a half-copied tree."""
        from pyarrow import fs

        filesystem, _ = self._fs
        with tempfile.TemporaryDirectory(prefix="phypush-last-", dir=local_root.parent) as side:
            held = []
            for k, rel in enumerate(last):  # out of the tree while the rest is copied
                held.append((rel, Path(side) / str(k)))
                os.replace(local_root / rel, held[-1][1])
            try:
                self.create()
                fs.copy_files(str(local_root), self._path(""), source_filesystem=fs.LocalFileSystem(),
                              destination_filesystem=filesystem, chunk_size=_COPY_BLOCK_BYTES, use_threads=True)
                for rel, path in held:
                    self._upload(path, rel)
            finally:
                for rel, path in held:  # the local tree stays whole for the caller
                    if path.exists():
                        os.replace(path, local_root / rel)

    @contextmanager
    def local_copy(self, name: str) -> Iterator[Path]:
        """A local path holding the file ``name`` (the file itself on a local folder), copied in
        blocks of 1 MiB (bounded memory), with the file's own base name."""
        if self.local_path is not None:
            yield self.local_path / name if name else self.local_path
            return
        with tempfile.TemporaryDirectory(prefix="phypush-get-") as scratch:
            local = Path(scratch) / (name.rsplit("/", 1)[-1] or self.name or "file")
            with self.open_input(name) as src, open(local, "wb") as dst:
                shutil.copyfileobj(src, dst, _COPY_BLOCK_BYTES)
            yield local


def exclusive_new_file(make_path: Callable[[], Path]) -> Path:
    """Create a new, empty file at the first name ``make_path()`` gives that nobody else has (O_EXCL),
    with a plain ``open()``'s mode (0o666 less the umask; ``tempfile.mkstemp`` would give 0o600, and
    recordings, datasets and runs are shared within a lab)."""
    while True:
        path = make_path()
        try:
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        except FileExistsError:
            continue
        os.close(fd)
        return path


def new_local_temp(path: Path) -> Path:
    """A new, empty, uniquely named temp file beside ``path`` (see ``exclusive_new_file``)."""
    return exclusive_new_file(lambda: path.with_name(_temp_name(path.name)))


def _brief(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text if len(text) <= 200 else text[:197] + "..."
