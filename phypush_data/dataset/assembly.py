"""Finish a staged dataset folder: episodes table, stats, info.json, card, manifest.

Shared by ``convert`` and ``merge``: both put the per-sample and window files in place first, then
call ``finish`` with the final episodes table.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import polars as pl
import pyarrow as pa
import pyarrow.parquet as pq

from phypush_data.dataset import card, croissant, manifest, stats
from phypush_data.dataset.dataset import conform, counts_of
from phypush_data.dataset.format import (
    CARD_PATH,
    EPISODE_COLUMNS,
    EPISODES_DIR,
    FORMAT_NAME,
    FORMAT_VERSION,
    INFO_PATH,
    SAMPLE_COLUMNS,
    STATS_PATH,
    arrow_schema,
    chunk_path,
    describe_columns,
    dumps_json,
    software_version,
    window_columns,
    write_text,
)
from phypush_data.dataset.splits import SplitRules, assign
from phypush_data.dataset.storage import write_table

EPISODE_STATS = ("mass_kg", "mu", "commanded_speed_mps", "n_samples", "contact_index", "window_start",
                 "sample_rate_hz")
SAMPLE_STATS = tuple(c.name for c in SAMPLE_COLUMNS if c.name not in ("episode_id", "t_ns", "sample_index"))


@dataclass
class Parts:
    """What the caller put in the staging folder and what ``finish`` needs to describe it."""

    samples_files: list[str]
    windows_files: list[str]
    sources: list[dict[str, Any]]
    sample_summaries: dict[str, stats.Summary]
    window_summaries: dict[str, stats.Summary]
    n_samples: int
    settings: dict[str, Any]  # "window", "masks" and "episode_id_rule" of info.json
    known_checksums: dict[str, str] = field(default_factory=dict)  # carried-over files
    history: list[dict[str, Any]] = field(default_factory=list)


def summarize_files(root: Path, files: Sequence[str], columns: Sequence[str]) -> dict[str, stats.Summary]:
    """Statistics of existing Parquet files (used for data carried over from an earlier version)."""
    parts = []
    for rel in files:
        pf = pq.ParquetFile(root / rel)
        have = [c for c in columns if c in pf.schema_arrow.names]
        parts.append(stats.summarize(pf.read(columns=have), have))
    return stats.merge_all(parts)


def label_episodes(episodes: pl.DataFrame, rules: SplitRules) -> pl.DataFrame:
    """Conform to the episodes schema and (re)derive domain and split."""
    return conform(assign(episodes, rules).lazy(), EPISODE_COLUMNS).collect()


def finish(staging: Path, episodes: pl.DataFrame, parts: Parts, *, rules: SplitRules, name: str,
           license: str, operation: dict[str, Any], creator: str | None = None,
           citation: str | None = None) -> str:
    """Write everything but the data files; return the content id (``manifest`` says what it hashes)."""
    episodes = label_episodes(episodes, rules)
    table = episodes.to_arrow()
    schema = arrow_schema(EPISODE_COLUMNS)
    known = table.select([f.name for f in schema]).cast(schema)
    extra = [c for c in table.column_names if c not in schema.names]
    for c in extra:
        known = known.append_column(c, table.column(c))
    episodes_file = chunk_path(EPISODES_DIR, 0)
    write_table(staging / episodes_file, known)
    length = int(parts.settings["window"]["length"])
    stats_doc = stats.stats_document({
        "episodes": stats.summarize(known, [c for c in EPISODE_STATS]),
        "samples": parts.sample_summaries, "windows": parts.window_summaries})
    write_text(staging / STATS_PATH, dumps_json(stats_doc))
    rates = sorted({float(r) for r in episodes["sample_rate_hz"].to_list()}) if episodes.height else []
    info = {
        "format": FORMAT_NAME, "format_version": FORMAT_VERSION, "software_version": software_version(),
        "name": name, "license": license, "creator": creator, "citation": citation,
        "description": "PhyPush single-push mass/friction dataset: episodes, per-sample signals, model windows.",
        "sample_rate_hz": rates[0] if len(rates) == 1 else None, "sample_rates_hz": rates,
        **parts.settings, "splits": rules.to_dict(),
        "counts": counts_of(episodes, parts.n_samples),
        "tables": {
            "episodes": {"files": [episodes_file], "rows": "one per push",
                         "features": describe_columns(EPISODE_COLUMNS)},
            "samples": {"files": parts.samples_files, "rows": "one per sample; one row group per push",
                        "features": describe_columns(SAMPLE_COLUMNS)},
            "windows": {"files": parts.windows_files, "rows": "one per valid push",
                        "features": describe_columns(window_columns(length))}},
        "sources": parts.sources,
        "history": [*parts.history, {**operation, "software_version": software_version()}],
    }
    write_text(staging / INFO_PATH, dumps_json(info))
    write_text(staging / CARD_PATH, card.render(info, stats_doc))
    # croissant.json before the manifest, so it is checksummed too; its sha256s are reused
    hashed = croissant.write(staging, info, known=parts.known_checksums)
    entries = manifest.build_manifest(staging, known={**parts.known_checksums, **hashed})
    return manifest.write_content_and_manifest(staging, entries)


def empty_windows(length: int) -> pa.Table:
    return arrow_schema(window_columns(length)).empty_table()
