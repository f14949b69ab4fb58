"""Parquet writing shared by convert and merge: one row group per push, bounded file size."""
from __future__ import annotations

from pathlib import Path
from typing import Callable

import pyarrow as pa
import pyarrow.parquet as pq

# One row group per push makes the fixed cost per column chunk dominate: snappy is ~3x faster
# than zstd here for ~15 % more bytes, and per-row-group dictionaries cost more than they save.
# Statistics on the id let readers skip row groups when filtering one push.
PARQUET_OPTIONS = {"compression": "snappy", "use_dictionary": False,
                   "write_statistics": ["episode_id", "sample_index"]}


class RowGroupWriter:
    """Write tables as row groups into a sequence of files, starting a new file once the current
    one reaches ``max_file_bytes``. ``name_for(k)`` gives the k-th file's path relative to
    ``root``. ``write`` returns ``(file number, row group)`` of what it wrote."""

    def __init__(self, root: Path, schema: pa.Schema, name_for: Callable[[int], str], *,
                 max_file_bytes: int, options: dict | None = None, make_parents: bool = True):
        self.root = Path(root)
        self.schema = schema
        self.name_for = name_for
        self.max_file_bytes = max_file_bytes
        self.options = dict(PARQUET_OPTIONS if options is None else options)
        self.files: list[str] = []
        self._sink: pa.OSFile | None = None
        self._writer: pq.ParquetWriter | None = None
        self._row_groups = 0
        self.make_parents = make_parents

    def write(self, table: pa.Table) -> tuple[int, int]:
        if self._writer is None:
            self._open()
        self._writer.write_table(table.cast(self.schema) if table.schema != self.schema else table,
                                 row_group_size=max(1, table.num_rows))
        position = (len(self.files) - 1, self._row_groups)
        self._row_groups += 1
        if self._sink is not None and self._sink.tell() >= self.max_file_bytes:
            self._close_file()
        return position

    def _open(self) -> None:
        rel = self.name_for(len(self.files))
        path = self.root / rel
        # make_parents=False: a worker orphaned by a killed parent fails here instead of
        # re-creating a staging folder that the next run already cleaned up
        path.parent.mkdir(parents=self.make_parents, exist_ok=True)
        self._sink = pa.OSFile(str(path), "wb")
        self._writer = pq.ParquetWriter(self._sink, self.schema, **self.options)
        self.files.append(rel)
        self._row_groups = 0

    def _close_file(self) -> None:
        if self._writer is not None:
            self._writer.close()
        if self._sink is not None:
            self._sink.close()
        self._writer, self._sink = None, None

    def close(self) -> list[str]:
        self._close_file()
        return list(self.files)

    def __enter__(self) -> "RowGroupWriter":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def write_table(path: Path, table: pa.Table, *, row_group_rows: int = 1 << 16) -> None:
    """One whole table into one file (episodes, windows)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    pq.write_table(table, path, compression="zstd", row_group_size=row_group_rows)
