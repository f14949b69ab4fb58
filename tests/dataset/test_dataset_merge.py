"""Merging datasets from several labs."""
from __future__ import annotations

import json
import shutil

import polars as pl
import pytest

from phypush_data.convert.build import convert
from phypush_data.convert.config import ConvertConfig
from phypush_data.dataset import SplitRules, merge, open_dataset
from phypush_data.errors import DatasetError, VersionError


@pytest.fixture(scope="module")
def lab_datasets(small_recordings, tmp_path_factory):
    root = tmp_path_factory.mktemp("labs")
    a = root / "lab_a"
    b = root / "lab_b"
    convert([small_recordings / "lab-a.mcap"], a, workers=1, license="CC-BY-4.0")
    convert([small_recordings / "lab-b.mcap", small_recordings / "real.mcap"], b, workers=1, license="CC-BY-4.0")
    return a, b


def test_merge_keeps_provenance_and_ids(lab_datasets, tmp_path):
    a, b = lab_datasets
    report = merge([a, b], tmp_path / "pooled")
    ds = open_dataset(tmp_path / "pooled")
    ds.verify()
    eps = ds.episodes().collect()
    ea, eb = (open_dataset(p).episodes().collect() for p in (a, b))
    assert eps.height == ea.height + eb.height == report.episodes
    assert eps["episode_id"].is_unique().all()
    assert set(eps["episode_id"]) == set(ea["episode_id"]) | set(eb["episode_id"])
    ids = dict(zip(eps["episode_id"], eps["origin_dataset_id"]))
    assert {ids[e] for e in ea["episode_id"]} == {open_dataset(a).content_id}
    assert {ids[e] for e in eb["episode_id"]} == {open_dataset(b).content_id}
    assert set(eps["lab"]) == {"lab_a", "lab_b", "lab_real"}
    assert ds.info["license"] == "CC-BY-4.0" and len(ds.info["sources"]) == 3
    assert ds.samples().select(pl.len()).collect().item() == ds.info["counts"]["samples"]
    assert ds.windows().collect().height == ds.info["counts"]["windows"]
    # every episode still points at its own row group
    import pyarrow.parquet as pq

    for row in eps.sample(10, seed=0).iter_rows(named=True):
        group = pq.ParquetFile(tmp_path / "pooled" / row["data_file"]).read_row_group(row["data_row_group"])
        assert set(group.column("episode_id").to_pylist()) == {row["episode_id"]}


def test_merge_rederives_splits_without_leakage(lab_datasets, tmp_path):
    a, b = lab_datasets
    rules = SplitRules(seed=3, group_by=("object", "surface", "mass_kg"))
    merge([a, b], tmp_path / "pooled", rules=rules)
    ds = open_dataset(tmp_path / "pooled")
    eps = ds.episodes().collect()
    assert eps.group_by("object", "surface", "mass_kg").agg(pl.col("split").n_unique())["split"].max() == 1
    assert ds.info["splits"]["seed"] == 3


def test_duplicates_are_kept_once_and_merge_into_an_input(lab_datasets, tmp_path):
    a, b = lab_datasets
    pooled = tmp_path / "pooled"
    merge([a, b], pooled)
    again = merge([pooled, a], pooled)  # merge into one of the inputs: a's pushes already there
    assert again.duplicates_dropped == open_dataset(a).info["counts"]["episodes"]
    ds = open_dataset(pooled)
    assert ds.episodes().collect()["episode_id"].is_unique().all()
    ds.verify()


def test_merge_refuses_other_major_versions_and_window_settings(lab_datasets, small_recordings, tmp_path):
    a, b = lab_datasets
    future = tmp_path / "future"
    shutil.copytree(b, future)
    info = json.loads((future / "meta" / "info.json").read_text())
    info["format_version"] = "2.0.0"
    (future / "meta" / "info.json").write_text(json.dumps(info))
    with pytest.raises(VersionError, match="different format MAJOR"):
        merge([a, future], tmp_path / "out")
    w40 = tmp_path / "w40"
    convert([small_recordings / "lab-b.mcap"], w40, config=ConvertConfig(window_length=40), workers=1)
    with pytest.raises(DatasetError, match="window/mask settings differ"):
        merge([a, w40], tmp_path / "out")
    assert not (tmp_path / "out").exists()
