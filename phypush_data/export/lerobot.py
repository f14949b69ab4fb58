"""Export a PhyPush dataset as a LeRobot v3 dataset (one episode per push), atomically.

>>> report = export_lerobot("datasets/sim", "exports/sim-lerobot", license="CC-BY-4.0")

Frames are the dataset's per-sample rows, read through the public Dataset API (``episodes()``,
``samples()``) in batches of pushes, so memory stays bounded for the paper's 31,759 pushes. The
folder is built in a hidden temp folder beside ``out`` and renamed into place: a killed export
leaves no half-written LeRobot dataset. See ``lerobot_layout`` for the layout and the LeRobot
version it follows.
"""
from __future__ import annotations

import json
import os
import shutil
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import polars as pl
import pyarrow as pa
import pyarrow.parquet as pq

from phypush_data.dataset import open_dataset
from phypush_data.dataset.staging import publish
from phypush_data.dataset.storage import RowGroupWriter
from phypush_data.errors import DatasetError, InputError
from phypush_data.export import lerobot_layout as L
from phypush_data.export.lerobot_stats import STAT_KEYS, aggregate, episode_stats

BATCH_FRAMES = 400_000  # frames read and written per batch of pushes (bounds memory)
UNLICENSED = ("", "unspecified", "none", "unknown", "noassertion")
DATA_OPTIONS = {"compression": "snappy", "use_dictionary": True}  # as LeRobot's ParquetWriter


@dataclass
class ExportReport:
    out: Path
    episodes: int
    frames: int
    tasks: int
    fps: int
    license: str
    data_files: list[str]
    features: list[str]
    omitted_signals: list[str] = field(default_factory=list)
    seconds: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        return {"out": str(self.out), "episodes": self.episodes, "frames": self.frames, "tasks": self.tasks,
                "fps": self.fps, "license": self.license, "data_files": self.data_files, "features": self.features,
                "omitted_signals": self.omitted_signals, "codebase_version": L.CODEBASE_VERSION,
                "lerobot_version": L.LEROBOT_VERSION, "seconds": round(self.seconds, 3)}


def is_unlicensed(value: Any) -> bool:
    return value is None or not isinstance(value, str) or value.strip().lower() in UNLICENSED


def _licence(info: dict[str, Any], given: str | None, root: Path) -> str:
    if given is not None:
        if is_unlicensed(given):
            raise InputError(f"--license {given!r} is not a licence; give an SPDX id such as CC-BY-4.0")
        return given.strip()
    if is_unlicensed(info.get("license")):
        raise DatasetError(f"has no licence (license: {info.get('license')!r}); refusing to export data "
                           "others cannot know they may use", path=root,
                           hint="pass --license SPDX (e.g. CC-BY-4.0) if you hold the rights")
    return str(info["license"]).strip()


def _fps(info: dict[str, Any], root: Path) -> int:
    rates = [float(r) for r in info.get("sample_rates_hz") or []]
    if len(rates) != 1 or rates[0] <= 0 or abs(rates[0] - round(rates[0])) > 1e-9:
        raise DatasetError(f"sample rates {rates} Hz: LeRobot needs one whole-number fps for every episode",
                           path=root, hint="export the pushes of each rate separately")
    return int(round(rates[0]))


def check_out(out: Path, overwrite: bool) -> None:
    """Refuse to replace anything but an earlier export (and that only with ``overwrite``)."""
    if out.exists() and not out.is_dir():
        raise InputError("exists and is not a folder", path=out, hint="choose another --out")
    if out.is_dir() and any(out.iterdir()):
        if not (out / L.PHYPUSH_PATH).is_file():
            raise InputError("exists, is not empty and is not a PhyPush LeRobot export; refusing to replace it",
                             path=out, hint="choose a new or empty --out folder")
        if not overwrite:
            raise InputError("an export exists here already", path=out, hint="pass --overwrite to replace it")


def _ordered(episodes: pl.DataFrame) -> tuple[pl.DataFrame, list[str]]:
    """Episodes split by split (LeRobot's splits are index ranges), dataset order within each,
    with episode_index, task and task_index."""
    rank = {s: i for i, s in enumerate(L.SPLIT_ORDER)}
    eps = (episodes.with_row_index("__order")
           .with_columns(pl.col("split").replace_strict(rank, default=len(rank), return_dtype=pl.Int32).alias("__rank"))
           .sort("__rank", "__order").drop("__rank", "__order")
           .with_row_index("episode_index").with_columns(pl.col("episode_index").cast(pl.Int64))
           .with_columns(pl.format("push the {} on the {} and estimate its mass and friction",
                                   pl.col("object").fill_null("object"), pl.col("surface").fill_null("surface"))
                         .alias("__task")))
    tasks = eps["__task"].unique(maintain_order=True).to_list()
    index = {t: i for i, t in enumerate(tasks)}
    eps = eps.with_columns(pl.col("__task").replace_strict(index, return_dtype=pl.Int64).alias("task_index"))
    return eps, tasks


def _signals(ds) -> tuple[list[L.Signal], list[str]]:
    """The signals to export: every sim-only one only when every frame has it (LeRobot features
    are never null, and a NaN-filled column would fail every LeRobot checker)."""
    sim_cols = [s.columns[0] for s in L.SIGNALS if s.sim_only]
    nulls = ds.collect(ds.samples().select(pl.len().alias("__n"), *[pl.col(c).null_count() for c in sim_cols])).row(
        0, named=True)
    omitted = [s.key for s in L.SIGNALS if s.sim_only and (nulls["__n"] == 0 or nulls[s.columns[0]] > 0)]
    return [s for s in L.SIGNALS if s.key not in omitted], omitted


def _batches(episodes: pl.DataFrame) -> list[pl.DataFrame]:
    out, start, frames = [], 0, 0
    n_samples = episodes["n_samples"].fill_null(0).to_list()
    for i, n in enumerate(n_samples):
        frames += int(n)
        if frames >= BATCH_FRAMES:
            out.append(episodes.slice(start, i + 1 - start))
            start, frames = i + 1, 0
    if start < episodes.height:
        out.append(episodes.slice(start))
    return out


def _frames(ds, batch: pl.DataFrame, signals: list[L.Signal], first_index: int) -> pl.DataFrame:
    """The LeRobot frames of a batch of pushes, in episode order, plus ``__t0_ns`` per frame."""
    sample_cols = sorted({c for s in signals if not s.per_episode for c in s.columns})
    ids = batch["episode_id"]
    samples = ds.collect(ds.samples().filter(pl.col("episode_id").is_in(ids.to_list()))
                         .select("episode_id", "sample_index", "t_s", "t_ns", *sample_cols))
    labels = batch.select("episode_id", "episode_index", "task_index", "mass_kg", "mu")
    f = (samples.join(labels, on="episode_id", how="inner").sort("episode_index", "sample_index")
         .with_columns(pl.int_range(pl.len(), dtype=pl.Int64).over("episode_index").alias("frame_index")))
    cols: list[pl.Expr] = []
    for s in signals:
        parts = [pl.col(c).cast(pl.Float32).fill_null(float("nan")) for c in s.columns]
        cols.append((pl.concat_list(parts).list.to_array(len(parts)) if len(parts) > 1 else parts[0]).alias(s.key))
    return f.select(*cols, pl.col("t_s").cast(pl.Float32).alias("timestamp"), "frame_index", "episode_index",
                    (pl.int_range(pl.len(), dtype=pl.Int64) + first_index).alias("index"), "task_index",
                    pl.col("t_ns").first().over("episode_index").alias("__t0_ns"))


def export_lerobot(dataset: str | Path, out: str | Path, *, license: str | None = None, overwrite: bool = False,
                   progress: Callable[[int], None] | None = None) -> ExportReport:
    """Write ``dataset`` as a LeRobot v3 dataset at ``out``; ``progress(n)`` after every n pushes."""
    t0 = time.perf_counter()
    ds = open_dataset(dataset)
    root = ds.path
    licence = _licence(ds.info, license, root)
    fps = _fps(ds.info, root)
    out = Path(out).absolute()
    check_out(out, overwrite)
    episodes, tasks = _ordered(ds.collect(ds.episodes()))
    if episodes.height == 0:
        raise DatasetError("has no pushes to export", path=root)
    signals, omitted = _signals(ds)
    features = {s.key: L.feature_of(s) for s in signals} | {k: dict(v) for k, v in L.DEFAULT_FEATURES.items()}
    dims = {k: int(v["shape"][0]) for k, v in features.items()}
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.parent / f".{out.name}.tmp-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    tmp.mkdir()
    try:
        meta, data_files, n_frames = _write_data(ds, tmp, episodes, signals, dims, progress)
        info = _info(fps, features, episodes, tasks, n_frames)
        _write_meta(tmp, episodes, meta, tasks, info, dims)
        _write_json(tmp / L.PHYPUSH_PATH, _provenance(ds, licence, signals, omitted, episodes))
        (tmp / L.CARD_PATH).write_text(_card(ds, licence, info), encoding="utf-8")
        publish(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return ExportReport(out=out, episodes=episodes.height, frames=n_frames, tasks=len(tasks), fps=fps,
                        license=licence, data_files=data_files, features=list(features), omitted_signals=omitted,
                        seconds=time.perf_counter() - t0)


def _write_data(ds, tmp: Path, episodes: pl.DataFrame, signals: list[L.Signal], dims: dict[str, int],
                progress: Callable[[int], None] | None) -> tuple[pl.DataFrame, list[str], int]:
    """Data files (one row group per episode) and the per-episode LeRobot columns."""
    writer = RowGroupWriter(tmp, schema=None, name_for=lambda k: L.DATA_PATH.format(
        chunk_index=L.chunk_file(k)[0], file_index=L.chunk_file(k)[1]),
        max_file_bytes=L.DATA_FILES_SIZE_IN_MB * 1024 * 1024, options=DATA_OPTIONS)
    metas: list[pl.DataFrame] = []
    n_frames = 0
    with writer:
        for batch in _batches(episodes):
            frames = _frames(ds, batch, signals, n_frames)
            t0_ns = frames.group_by("episode_index", maintain_order=True).agg(pl.col("__t0_ns").first())
            frames = frames.drop("__t0_ns")
            table = frames.to_arrow()
            writer.schema = writer.schema or table.schema
            lengths = frames.group_by("episode_index", maintain_order=True).len()
            rows, offset = [], 0
            for ep, n in lengths.iter_rows():
                file_number, _ = writer.write(table.slice(offset, n))
                chunk, file = L.chunk_file(file_number)
                rows.append((ep, n, chunk, file, n_frames + offset, n_frames + offset + n))
                offset += n
            n_frames += offset
            placed = pl.DataFrame(rows, schema={"episode_index": pl.Int64, "length": pl.Int64,
                                                "data/chunk_index": pl.Int64, "data/file_index": pl.Int64,
                                                "dataset_from_index": pl.Int64, "dataset_to_index": pl.Int64},
                                  orient="row")
            stats = episode_stats(frames, dims)
            metas.append(placed.join(stats, on="episode_index").join(
                t0_ns.rename({"__t0_ns": "t_start_ns"}), on="episode_index"))
            if progress:
                progress(batch.height)
    missing = set(episodes["episode_index"].to_list()) - {i for m in metas for i in m["episode_index"].to_list()}
    if missing:
        raise DatasetError(f"{len(missing)} push(es) have no samples in the per-sample table", path=ds.path,
                           hint="check the dataset with `phypush-data inspect` / Dataset.verify()")
    return pl.concat(metas), writer.files, n_frames


def _info(fps: int, features: dict, episodes: pl.DataFrame, tasks: list[str], n_frames: int) -> dict[str, Any]:
    splits, start = {}, 0
    counts = episodes.group_by("split", maintain_order=True).len()
    for split, n in counts.iter_rows():  # episodes are grouped by split: each is one range
        splits[str(split)] = f"{start}:{start + n}"
        start += n
    robots = sorted({str(r) for r in episodes["robot"].drop_nulls().to_list()})
    # key order of LeRobot's DatasetInfo.to_dict()
    return {"codebase_version": L.CODEBASE_VERSION, "fps": fps, "features": features,
            "total_episodes": episodes.height, "total_frames": n_frames, "total_tasks": len(tasks),
            "chunks_size": L.CHUNKS_SIZE, "data_files_size_in_mb": L.DATA_FILES_SIZE_IN_MB,
            "video_files_size_in_mb": L.VIDEO_FILES_SIZE_IN_MB, "data_path": L.DATA_PATH, "video_path": None,
            "robot_type": ",".join(robots) or None, "splits": splits}


def _episode_table(episodes: pl.DataFrame, meta: pl.DataFrame, dims: dict[str, int]) -> pl.DataFrame:
    phypush = [c for c in episodes.columns if not c.startswith("__") and c not in L.LAYOUT_COLUMNS
               and c not in L.LEROBOT_EPISODE_COLUMNS and c != "task_index"]
    stats = [f"stats/{k}/{s}" for k in dims for s in STAT_KEYS]
    joined = episodes.select("episode_index", pl.concat_list("__task").alias("tasks"), *phypush).join(
        meta, on="episode_index", how="left").sort("episode_index")
    lead = ["episode_index", "tasks", "length", "data/chunk_index", "data/file_index", "dataset_from_index",
            "dataset_to_index"]
    return joined.select(*lead, *stats, pl.lit(0, dtype=pl.Int64).alias("meta/episodes/chunk_index"),
                         pl.lit(0, dtype=pl.Int64).alias("meta/episodes/file_index"), "t_start_ns", *phypush)


def _write_meta(tmp: Path, episodes: pl.DataFrame, meta: pl.DataFrame, tasks: list[str], info: dict[str, Any],
                dims: dict[str, int]) -> None:
    table = _episode_table(episodes, meta, dims)
    # LeRobot splits episode metadata at the data file size too; each file knows its own place
    per_file = max(1, int(table.height * (L.DATA_FILES_SIZE_IN_MB * 1024 * 1024) / max(table.estimated_size(), 1)))
    for k, start in enumerate(range(0, table.height, per_file)):
        chunk, file = L.chunk_file(k)
        part = table.slice(start, per_file).with_columns(pl.lit(chunk, dtype=pl.Int64).alias("meta/episodes/chunk_index"),
                                                         pl.lit(file, dtype=pl.Int64).alias("meta/episodes/file_index"))
        path = tmp / L.EPISODES_PATH.format(chunk_index=chunk, file_index=file)
        path.parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(part.to_arrow(), path, compression="snappy")
    pq.write_table(tasks_table(tasks), tmp / L.TASKS_PATH)
    _write_json(tmp / L.INFO_PATH, info)
    _write_json(tmp / L.STATS_PATH, aggregate(meta.sort("episode_index"), dims))


def tasks_table(tasks: list[str]) -> pa.Table:
    """meta/tasks.parquet as LeRobot's pandas ``to_parquet`` writes it: column task_index and the
    task text as the (named) pandas index, so ``pd.read_parquet`` gives LeRobot's ``tasks`` frame."""
    table = pa.table({"task_index": pa.array(range(len(tasks)), pa.int64()), "task": pa.array(tasks, pa.string())})
    pandas_meta = {
        "index_columns": ["task"],
        "column_indexes": [{"name": None, "field_name": None, "pandas_type": "unicode", "numpy_type": "object",
                            "metadata": {"encoding": "UTF-8"}}],
        "columns": [{"name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64",
                     "metadata": None},
                    {"name": "task", "field_name": "task", "pandas_type": "unicode", "numpy_type": "object",
                     "metadata": None}],
        "creator": {"library": "pyarrow", "version": pa.__version__}, "pandas_version": "2.2.3"}
    return table.replace_schema_metadata({b"pandas": json.dumps(pandas_meta).encode()})


def _provenance(ds, licence: str, signals: list[L.Signal], omitted: list[str], episodes: pl.DataFrame) -> dict:
    from phypush_data.dataset.format import software_version

    info = ds.info
    return {"format": L.EXPORT_FORMAT, "format_version": L.EXPORT_VERSION, "codebase_version": L.CODEBASE_VERSION,
            "lerobot_version": L.LEROBOT_VERSION, "software_version": software_version(), "license": licence,
            "source": {"name": info.get("name"), "content_id": ds.content_id,
                       "format_version": info.get("format_version"), "license": info.get("license"),
                       **{k: info[k] for k in ("creator", "citation") if k in info}},
            "features": {s.key: {"columns": list(s.columns), "unit": s.unit, "description": s.description,
                                 "per_episode": s.per_episode} for s in signals},
            "omitted_signals": omitted,
            "episode_columns": [c for c in episodes.columns if not c.startswith("__")
                                and c not in L.LAYOUT_COLUMNS and c != "task_index"],
            "time": "timestamp = seconds since the push's first sample (float32); t_start_ns (episodes) = "
                    "that sample's recording time"}


def _card(ds, licence: str, info: dict[str, Any]) -> str:
    """A Hugging Face dataset card (the YAML front matter is what the Hub reads)."""
    name = ds.info.get("name") or ds.path.name
    lines = ["---", f"license: {licence.lower()}", "task_categories:", "- robotics", "tags:", "- LeRobot",
             "- phypush", "configs:", "- config_name: default", "  data_files: data/*/*.parquet", "---", "",
             f"# {name} (PhyPush pushes as a LeRobot v3 dataset)", "",
             f"Exported from PhyPush dataset `{ds.content_id}` (format {ds.format_version}). One episode per push, "
             f"{info['total_episodes']} episodes, {info['total_frames']} frames at {info['fps']} fps. Layout: LeRobot "
             f"codebase {L.CODEBASE_VERSION} (LeRobot {L.LEROBOT_VERSION}). Units and the meaning of every feature: "
             f"`{L.PHYPUSH_PATH}`. Licence: {licence}.", "",
             "| feature | shape | names |", "|---|---|---|"]
    lines += [f"| `{k}` | {v['shape']} | {', '.join(v['names'] or []) or '-'} |" for k, v in info["features"].items()]
    return "\n".join(lines) + "\n"


def _write_json(path: Path, obj: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    # NaN stays NaN (as LeRobot's write_json does) for a feature without any known value
    path.write_text(json.dumps(obj, indent=4, ensure_ascii=False) + "\n", encoding="utf-8")
