"""The Dataset API: the one door through which models read PhyPush data.

>>> ds = open_dataset("data/phypush-sim")
>>> ds.windows(split="train").collect()          # polars, fixed-size list columns
>>> ds.arrays(split="test", domain="ood_m")      # dict of numpy arrays
>>> ds.torch(split="train").loader(batch_size=64, shuffle=True)   # torch, imported lazily
"""
from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np
import polars as pl
import pyarrow as pa

from phypush_data.dataset import manifest, paths
from phypush_data.dataset.format import (
    EPISODE_COLUMNS,
    FORMAT_VERSION,
    SAMPLE_COLUMNS,
    WINDOW_SIGNALS,
    Column,
    arrow_schema,
    check_compatible,
    read_info,
    window_columns,
)
from phypush_data.errors import DatasetError, InputError

LABEL_COLUMNS = ("source", "robot", "object", "surface", "mass_kg", "mu", "mu_source", "domain", "split")
SCALAR_ARRAYS = ("mass_kg", "mu")


def open_dataset(path: str | Path, version: str = "1") -> "Dataset":
    """Open a dataset folder. ``version`` is the format MAJOR the caller was written for; a
    dataset of another MAJOR raises VersionError with a migration hint. Newer MINOR versions load
    (unknown fields are ignored); older MINOR versions load with added fields as nulls."""
    root = Path(path)
    info = read_info(root)
    check_compatible(info["format_version"], wanted_major=version, path=root / "meta/info.json")
    # every listed file is checked before anything is read (see ``paths``)
    paths.check_tables(root, info)
    return Dataset(root, info)


def _as_list(x: str | Iterable[str] | None) -> list[str] | None:
    if x is None:
        return None
    return [x] if isinstance(x, str) else list(x)


def conform(lf: pl.LazyFrame, columns: Sequence[Column]) -> pl.LazyFrame:
    """Add known columns an older writer lacked (as typed nulls); keep unknown ones at the end."""
    have = lf.collect_schema().names()
    missing = [c for c in columns if c.name not in have]
    if missing:
        empty = pl.from_arrow(arrow_schema(tuple(missing)).empty_table())
        lf = lf.with_columns([pl.lit(None, dtype=empty.schema[c.name]).alias(c.name) for c in missing])
    known = [c.name for c in columns]
    return lf.select(known + [n for n in have if n not in known])


# What polars and Arrow raise on a table file they cannot read (corrupt Parquet, wrong schema).
_READ_ERRORS = (pl.exceptions.PolarsError, pa.ArrowException, OSError)


@contextmanager
def reading_tables(root: Path, what: str = "the dataset's tables"):
    """Turn a polars/Arrow read failure into one DatasetError line naming the dataset: a damaged
    dataset from another lab must never end in a traceback."""
    try:
        yield
    except _READ_ERRORS as exc:
        first = " ".join(str(exc).split())[:240] or type(exc).__name__
        raise DatasetError(f"cannot read {what} ({type(exc).__name__}: {first})", path=root,
                           hint="check it with `phypush-data inspect` / Dataset.verify()") from None


def _scan(root: Path, files: list[Path], columns: Sequence[Column]) -> pl.LazyFrame:
    """``files`` come from ``Dataset.table_files`` (confined, checked just now)."""
    if not files:
        return pl.from_arrow(arrow_schema(tuple(columns)).empty_table()).lazy()
    # one scan per file, each conformed: files written by different MINOR versions may differ
    with reading_tables(root):  # conforming reads each file's schema now
        return pl.concat([conform(pl.scan_parquet(f), columns) for f in files], how="diagonal_relaxed")


class Dataset:
    """A converted dataset folder (see ``open_dataset``)."""

    def __init__(self, root: Path, info: dict[str, Any]):
        self.path = Path(root)
        self.info = info

    # -- description ----------------------------------------------------------------------
    @property
    def format_version(self) -> str:
        return str(self.info["format_version"])

    @property
    def window_length(self) -> int:
        return int(self.info["window"]["length"])

    @property
    def content_id(self) -> str:
        return manifest.content_id(self.path)

    def __repr__(self) -> str:
        c = self.info.get("counts", {})
        return (f"Dataset({str(self.path)!r}, format {self.format_version}, {c.get('episodes', '?')} episodes, "
                f"{c.get('windows', '?')} windows)")

    def table_entries(self, table: str) -> list[str]:
        """The info.json file list of ``table`` (relative paths, each lexically confined)."""
        return paths.table_entries(self.path, self.info, table)

    def table_files(self, table: str) -> list[Path]:
        """The files of ``table``, re-checked on every call (confined, present, regular, no
        symlink on the way): the folder may have changed since it was opened."""
        return paths.table_files(self.path, self.info, table)

    # -- tables -----------------------------------------------------------------------------
    def collect(self, frame: pl.LazyFrame) -> pl.DataFrame:
        """``frame.collect()`` for a frame built from this dataset's tables.

        A table file that cannot be read (corrupt Parquet, wrong schema) surfaces only when a lazy
        frame is collected, as a polars or Arrow error; this turns it into one DatasetError line
        naming the dataset, so a damaged dataset from another lab never ends in a traceback."""
        with reading_tables(self.path):
            return frame.collect()

    def episodes(self) -> pl.LazyFrame:
        """One row per push (valid or not), with labels, domain, split and quality flags."""
        return _scan(self.path, self.table_files("episodes"), EPISODE_COLUMNS)

    def samples(self) -> pl.LazyFrame:
        """Every sample at the recorded rate; simulation-only signals are null for real data."""
        return _scan(self.path, self.table_files("samples"), SAMPLE_COLUMNS)

    def windows(self, split: str | Iterable[str] | None = None, domain: str | Iterable[str] | None = None,
                source: str | Iterable[str] | None = None) -> pl.LazyFrame:
        """One row per valid push: labels plus the model window and the aligned physics windows."""
        win = _scan(self.path, self.table_files("windows"), window_columns(self.window_length))
        labels = self.episodes().select("episode_id", *LABEL_COLUMNS)
        lf = win.join(labels, on="episode_id", how="left", maintain_order="left")
        for name, wanted in (("split", split), ("domain", domain), ("source", source)):
            values = _as_list(wanted)
            if values is not None:
                lf = lf.filter(pl.col(name).is_in(values))
        first = ["episode_id", *LABEL_COLUMNS, "window_start"]
        with reading_tables(self.path):
            return lf.select(first + [n for n in lf.collect_schema().names() if n not in first])

    # -- numpy / torch ---------------------------------------------------------------------------
    def arrays(self, split: str | Iterable[str] | None = None, domain: str | Iterable[str] | None = None,
               *, source: str | Iterable[str] | None = None, signals: Sequence[str] | None = None,
               dtype: Any = np.float32) -> dict[str, np.ndarray]:
        """Windows as numpy: ``(N, L)`` per signal (NaN / False where a source lacks it),
        ``mass_kg``/``mu`` ``(N,)`` (NaN when unknown), ``has_truth`` ``(N,)``, ``episode_id``."""
        names = list(signals) if signals is not None else [s[0] for s in WINDOW_SIGNALS]
        unknown = set(names) - {s[0] for s in WINDOW_SIGNALS}
        if unknown:
            raise InputError(f"unknown window signal(s) {sorted(unknown)}; known: {[s[0] for s in WINDOW_SIGNALS]}")
        table = self.collect(self.windows(split, domain, source).select(
            "episode_id", "domain", "split", *SCALAR_ARRAYS, *names)).to_arrow()
        return table_arrays(table, names, self.window_length, dtype)

    def torch(self, split: str | Iterable[str] | None = None, domain: str | Iterable[str] | None = None,
              *, source: str | Iterable[str] | None = None, signals: Sequence[str] | None = None):
        """A ``torch.utils.data.Dataset`` over the same rows as ``windows()`` (torch loaded here)."""
        from phypush_data.dataset.torch_view import WindowTensorDataset

        return WindowTensorDataset(self.arrays(split, domain, source=source, signals=signals))

    # -- integrity ---------------------------------------------------------------------------
    def verify(self) -> int:
        """Check the file lists, the folder tree and every sha256 (see ``manifest.verify``)."""
        return manifest.verify(self.path)

    def describe(self) -> dict[str, Any]:
        return describe_info(self.path, self.info)


def table_arrays(table: pa.Table, names: Sequence[str], length: int, dtype: Any) -> dict[str, np.ndarray]:
    n = table.num_rows
    out: dict[str, np.ndarray] = {"episode_id": np.asarray(table.column("episode_id").to_pylist(), dtype=object)}
    for name in ("domain", "split"):
        out[name] = np.asarray(table.column(name).to_pylist(), dtype=object)
    for name in SCALAR_ARRAYS:
        col = table.column(name).combine_chunks()
        out[name] = np.asarray(col.to_numpy(zero_copy_only=False), dtype=np.float64).astype(dtype)
    has_truth = np.zeros(n, dtype=bool)
    for name in names:
        col = table.column(name).combine_chunks()
        if col.type.list_size != length:
            raise DatasetError(f"window column {name} has length {col.type.list_size}, expected {length}")
        values = col.values.slice(col.offset * length, n * length)
        is_bool = pa.types.is_boolean(values.type)
        flat = values.fill_null(False) if is_bool else values
        block = np.asarray(flat.to_numpy(zero_copy_only=False)).reshape(n, length)
        present = np.asarray(col.is_valid().to_numpy(zero_copy_only=False), dtype=bool)
        if is_bool:
            block = block & present[:, None]
        else:
            block = block.astype(dtype, copy=True)
            block[~present] = np.nan
        out[name] = np.ascontiguousarray(block)
        if name == "a_obj_mps2":
            has_truth = present
    out["has_truth"] = has_truth
    return out


def _count_by(df: pl.DataFrame, *cols: str) -> dict:
    if df.height == 0:
        return {}
    if len(cols) == 1:
        g = df.group_by(cols[0]).len().sort(cols[0])
        return {str(k): int(v) for k, v in zip(g[cols[0]], g["len"])}
    out: dict[str, dict[str, int]] = {}
    g = df.group_by(list(cols)).len().sort(list(cols))
    for a, b, v in zip(g[cols[0]], g[cols[1]], g["len"]):
        out.setdefault(str(a), {})[str(b)] = int(v)
    return out


def counts_of(episodes: pl.DataFrame, n_samples: int) -> dict[str, Any]:
    """The ``counts`` block of info.json, from the final episodes table."""
    valid = episodes.filter(pl.col("valid"))
    invalid = episodes.filter(~pl.col("valid")).with_columns(
        pl.col("invalid_reason").str.split(":").list.first().alias("reason"))
    return {"episodes": episodes.height, "windows": valid.height, "invalid": invalid.height, "samples": n_samples,
            "episodes_by_split": _count_by(episodes, "split"), "episodes_by_domain": _count_by(episodes, "domain"),
            "episodes_by_source": _count_by(episodes, "source"),
            "windows_by_split": _count_by(valid, "split"), "windows_by_domain": _count_by(valid, "domain"),
            "windows_by_split_domain": _count_by(valid, "split", "domain"),
            "invalid_reasons": _count_by(invalid, "reason")}


def describe_info(root: Path, info: dict[str, Any]) -> dict[str, Any]:
    counts = info.get("counts", {})
    return {"kind": "dataset", "path": str(root), "name": info.get("name", ""),
            "content_id": manifest.content_id(root), "license": info.get("license"),
            "format_version": info.get("format_version"), "reader_format_version": FORMAT_VERSION,
            "software_version": info.get("software_version"), "sample_rates_hz": info.get("sample_rates_hz"),
            "window": {"length": info.get("window", {}).get("length"),
                       "pre_contact": info.get("window", {}).get("pre_contact")},
            "n_sources": len(info.get("sources", [])), "counts": counts}


def describe(path: str | Path) -> dict[str, Any]:
    """Summary of a dataset folder for ``inspect``: content id, version, counts per split/domain."""
    root = Path(path)
    info = read_info(root)
    # lexical check of the file lists only: ``inspect`` should flag a hostile dataset, yet still
    # describe one that merely lost a file (``verify`` names that)
    paths.all_table_entries(root, info)
    return describe_info(root, info)


def format_description(d: dict[str, Any]) -> str:
    """Human-readable text of ``describe``'s dict (used by ``phypush-data inspect DATASET``)."""
    c = d.get("counts", {})
    lines = [f"{d['path']}: PhyPush dataset {d.get('name') or ''} (format {d['format_version']}, written by phypush "
             f"{d.get('software_version')}; this build reads {d['reader_format_version']})",
             f"  content id {d['content_id']}",
             f"  {c.get('episodes', 0)} pushes from {d.get('n_sources', 0)} recording(s), {c.get('windows', 0)} windows "
             f"(window {d['window']['length']} samples, pre-contact {d['window']['pre_contact']}), "
             f"{c.get('samples', 0)} samples at {d.get('sample_rates_hz')} Hz; licence {d.get('license')}",
             f"  sources: {', '.join(f'{k} {v}' for k, v in c.get('episodes_by_source', {}).items()) or '-'}"]
    by = c.get("windows_by_split_domain", {})
    domains = sorted({k for per in by.values() for k in per})
    if domains:
        lines.append("  windows  " + "".join(f"{x:>10s}" for x in domains))
        for split in ("train", "val", "test"):
            if split in by:
                lines.append(f"  {split:7s}  " + "".join(f"{by[split].get(x, 0):10d}" for x in domains))
    for reason, n in c.get("invalid_reasons", {}).items():
        lines.append(f"  no window: {n} push(es): {reason}")
    return "\n".join(lines)
