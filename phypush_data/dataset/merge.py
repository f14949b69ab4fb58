"""Merge datasets from several labs into one, keeping each push's provenance.

- Inputs must share the format MAJOR version and the window/mask settings (windows of different
  shapes or alignments cannot be pooled).
- Episode ids are stable (format.py ``episode_id_rule``), so they stay unique: a push present in
  two inputs (the same push, even from re-recorded bytes under ``stable-1``) is kept once, from
  the first input.
- Each push keeps its lab, robot, robot profile (``robot_profile``/``_id``, ``randomized``) and gains
  ``origin_dataset_id`` (the content id of the input it came from, unless it already had one from an
  earlier merge). Each source recording keeps its profile's name, id and values in ``sources``;
  profiles are never pooled or refused, and the history lists each input's profiles.
- Domains and splits are re-derived over the union with one rule set (grouped, so no push or group
  lands in two splits); stats, manifest and card are rewritten.
- Licences: each source recording keeps its dataset's licence (``sources[].license``) and each
  input's is in the history. The merged dataset's licence is the inputs' when they all agree;
  inputs with different licences (two SPDX ids, or a licence and "unspecified") are refused
  unless ``license`` names the merged dataset's licence (the caller's call, e.g. the stricter).
- Episode ids: inputs made with one id rule (format.py ``episode_id_rule``) keep it; a merge of
  ``stable-1`` and ``recording-sha256`` inputs is recorded as ``mixed`` (ids stay unique: the two
  rules' ids never look alike, but the same push under both rules is not recognised as one).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

import polars as pl
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from phypush_data.dataset.assembly import SAMPLE_STATS, Parts, finish, summarize_files
from phypush_data.dataset.card import robot_profiles
from phypush_data.dataset.dataset import Dataset, open_dataset, reading_tables
from phypush_data.dataset.format import (
    FORMAT_VERSION,
    ID_RULE_LEGACY,
    SAMPLES_DIR,
    UNSPECIFIED_LICENSE,
    WINDOWS_DIR,
    chunk_path,
    parse_version,
    read_info,
)
from phypush_data.dataset.manifest import content_id, read_manifest
from phypush_data.dataset.paths import confined_file
from phypush_data.dataset.splits import SplitRules
from phypush_data.dataset.staging import link_or_copy, locked, staged
from phypush_data.dataset.storage import RowGroupWriter, write_table
from phypush_data.errors import DatasetError, InputError, VersionError


@dataclass
class MergeReport:
    out: Path
    content_id: str
    inputs: list[dict[str, Any]]
    episodes: int
    duplicates_dropped: int
    counts: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {"out": str(self.out), "content_id": self.content_id, "inputs": self.inputs,
                "episodes": self.episodes, "duplicates_dropped": self.duplicates_dropped, "counts": self.counts}


def _check_inputs(paths: list[Path]) -> list[Dataset]:
    if len(paths) < 1:
        raise InputError("merge needs at least one dataset")
    infos = [read_info(p) for p in paths]
    majors = {p: parse_version(i["format_version"], path=p)[0] for p, i in zip(paths, infos)}
    if len(set(majors.values())) > 1:
        listing = ", ".join(f"{p} is {infos[k]['format_version']}" for k, p in enumerate(paths))
        raise VersionError(f"cannot merge datasets of different format MAJOR versions ({listing})",
                           hint="re-convert the older ones from their recordings with one phypush version")
    datasets = [open_dataset(p, version=str(parse_version(FORMAT_VERSION)[0])) for p in paths]
    key0 = (datasets[0].info.get("window"), datasets[0].info.get("masks"))
    for ds in datasets[1:]:
        if (ds.info.get("window"), ds.info.get("masks")) != key0:
            raise DatasetError(f"window/mask settings differ from {datasets[0].path}'s; windows of different "
                               "shapes cannot be pooled", path=ds.path,
                               hint="re-convert with the same --window/--pre-contact/smoothing")
    return datasets


def _copy_table_files(ds: Dataset, table: str, table_dir: str, keep: set[str], staging: Path, start: int,
                      old_sums: dict[str, str], known: dict[str, str], *, per_push: bool
                      ) -> tuple[list[str], dict[str, str], dict[str, tuple[str, int]]]:
    """Link each file of ``table`` (or rewrite it without dropped episodes). Returns the new
    names, the renaming of linked files, and for rewritten per-sample files the new
    (data_file, row group) of each kept episode."""
    files: list[str] = []
    renamed: dict[str, str] = {}
    placement: dict[str, tuple[str, int]] = {}
    value_set = pa.array(sorted(keep), type=pa.string())
    where = f"meta/info.json tables.{table}.files"
    for rel in ds.table_entries(table):
        # confined, regular, no symlink on the way: an outside file is never read or linked in
        pf = pq.ParquetFile(confined_file(ds.path, rel, where=where))
        ids = pf.read(columns=["episode_id"]).column("episode_id")
        if pc.all(pc.is_in(ids, value_set=value_set)).as_py() in (True, None):
            new = chunk_path(table_dir, start + len(files))
            link_or_copy(ds.path, rel, staging / new, where=where)
            if rel in old_sums:
                known[new] = old_sums[rel]
            files.append(new)
            renamed[rel] = new
        elif per_push:  # keep one row group per push
            first = start + len(files)
            writer = RowGroupWriter(staging, pf.schema_arrow, lambda k: chunk_path(table_dir, first + k),
                                    max_file_bytes=1 << 62)
            with writer:
                for g in range(pf.num_row_groups):
                    group = pf.read_row_group(g)
                    eid = group.column("episode_id")[0].as_py()
                    if eid in keep:
                        k, rg = writer.write(group)
                        placement[eid] = (writer.files[k], rg)
            files.extend(writer.files)
        else:
            t = pf.read()
            new = chunk_path(table_dir, start + len(files))
            write_table(staging / new, t.filter(pc.is_in(t.column("episode_id"), value_set=value_set)))
            files.append(new)
    return files, renamed, placement


def _placed(eps: pl.DataFrame, renamed: dict[str, str], placement: dict[str, tuple[str, int]]) -> pl.DataFrame:
    """Point each episode at its per-sample file in the merged dataset."""
    moved = pl.DataFrame({"episode_id": list(placement), "new_file": [v[0] for v in placement.values()],
                          "new_group": [v[1] for v in placement.values()]},
                         schema={"episode_id": pl.String, "new_file": pl.String, "new_group": pl.Int32})
    return (eps.join(moved, on="episode_id", how="left", maintain_order="left")
            .with_columns(pl.coalesce(pl.col("new_file"), pl.col("data_file").replace_strict(
                              renamed, default=None, return_dtype=pl.String)).alias("data_file"),
                          pl.coalesce(pl.col("new_group"), pl.col("data_row_group")).alias("data_row_group"))
            .drop("new_file", "new_group"))


def _licence(ds: Dataset) -> str:
    return str(ds.info.get("license") or UNSPECIFIED_LICENSE)


def merged_licence(datasets: list[Dataset], license: str | None) -> str:
    """The merged dataset's licence: ``license`` if given, else the inputs' common one; refuses
    inputs whose licences differ (data must not silently change its terms)."""
    if license is not None:
        return license
    found = {_licence(ds) for ds in datasets}
    if len(found) == 1:
        return found.pop()
    listing = ", ".join(f"{ds.path} is {_licence(ds)}" for ds in datasets)
    raise InputError(f"the inputs have different licences ({listing})",
                     hint="pass --license SPDX for the merged dataset (each source keeps its own licence "
                          "in info.json sources); check that the terms allow it")


def _common(datasets: list[Dataset], key: str) -> str | None:
    values = {ds.info.get(key) for ds in datasets}
    return values.pop() if len(values) == 1 else None


def merge(inputs: Iterable[str | Path], out: str | Path, *, rules: SplitRules | None = None,
          name: str | None = None, license: str | None = None, creator: str | None = None,
          citation: str | None = None) -> MergeReport:
    """Merge the datasets ``inputs`` into a new dataset at ``out`` (replaced atomically)."""
    paths = [Path(p) for p in inputs]
    datasets = _check_inputs(paths)
    out_licence = merged_licence(datasets, license)  # before anything is written
    id_rules = {str(ds.info.get("episode_id_rule", ID_RULE_LEGACY)) for ds in datasets}
    ids = [content_id(ds.path) for ds in datasets]
    seen: set[str] = set()
    frames, duplicates = [], 0
    with locked(out) as target, staged(target) as stage, reading_tables(Path(out), "the merge inputs' tables"):
        staging = stage.path
        samples_files: list[str] = []
        windows_files: list[str] = []
        known: dict[str, str] = {}
        sources: list[dict] = []
        for ds, cid in zip(datasets, ids):
            with reading_tables(ds.path):  # a damaged input is named, not a traceback
                eps = ds.collect(ds.episodes())
                keep_mask = ~eps["episode_id"].is_in(list(seen))
                duplicates += int((~keep_mask).sum())
                eps = eps.filter(keep_mask)
                keep = set(eps["episode_id"].to_list())
                seen |= keep
                old_sums = read_manifest(ds.path)
                new_s, renamed, placement = _copy_table_files(ds, "samples", SAMPLES_DIR, keep, staging,
                                                              len(samples_files), old_sums, known, per_push=True)
                new_w, _, _ = _copy_table_files(ds, "windows", WINDOWS_DIR, keep, staging, len(windows_files),
                                                old_sums, known, per_push=False)
                samples_files += new_s
                windows_files += new_w
                eps = _placed(eps, renamed, placement).with_columns(pl.col("origin_dataset_id").fill_null(pl.lit(cid)))
                frames.append(eps)
                sources += [{**s, "origin_dataset_id": s.get("origin_dataset_id") or cid,
                             "license": s.get("license") or _licence(ds)} for s in ds.info.get("sources", [])
                            if s.get("sha256") not in {x.get("sha256") for x in sources}]
        episodes = pl.concat(frames, how="diagonal_relaxed")
        win_cols = [c for c in datasets[0].windows().collect_schema().names()
                    if c not in ("episode_id", "source", "robot", "object", "surface", "mu_source", "domain", "split",
                                 "mass_kg", "mu")]
        n_samples = int(sum(episodes["n_samples"].to_list()))
        settings = {"window": datasets[0].info["window"], "masks": datasets[0].info["masks"],
                    "episode_id_rule": id_rules.pop() if len(id_rules) == 1 else "mixed"}
        parts = Parts(samples_files=samples_files, windows_files=windows_files, sources=sources,
                      sample_summaries=summarize_files(staging, samples_files, SAMPLE_STATS),
                      window_summaries=summarize_files(staging, windows_files, win_cols),
                      n_samples=n_samples, settings=settings, known_checksums=known)
        merged_rules = rules or SplitRules.from_dict(datasets[0].info["splits"], stored=True)
        # each input's robot profiles (its sources keep theirs, values included: nothing is pooled)
        inputs_doc = [{"content_id": cid, "name": ds.info.get("name", ""), "format_version": ds.format_version,
                       "license": _licence(ds), "creator": ds.info.get("creator"),
                       "episodes": int(ds.info.get("counts", {}).get("episodes", 0)),
                       "robot_profiles": [{"name": p["name"], "id": p["id"]}
                                          for p in robot_profiles(ds.info.get("sources", []))]}
                      for ds, cid in zip(datasets, ids)]
        new_id = finish(staging, episodes, parts, rules=merged_rules,
                        name=name if name is not None else target.name,
                        license=out_licence, creator=creator if creator is not None else _common(datasets, "creator"),
                        citation=citation if citation is not None else _common(datasets, "citation"),
                        operation={"operation": "merge", "inputs": inputs_doc, "duplicates_dropped": duplicates})
    result = open_dataset(out)
    return MergeReport(out=Path(out), content_id=new_id, inputs=inputs_doc, episodes=episodes.height,
                       duplicates_dropped=duplicates, counts=result.info["counts"])

