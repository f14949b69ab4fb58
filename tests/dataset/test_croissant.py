"""Issue 13 item 3: `convert` writes croissant.json (Croissant 1.1) that mlcroissant validates and reads,
and Hugging Face `datasets` reads the windows table."""
from __future__ import annotations

import itertools
import json
import os

import numpy as np
import pytest

from phypush_data import open_dataset
from phypush_data.convert import synthetic
from phypush_data.convert.build import convert
from phypush_data.dataset import manifest
from phypush_data.records import Source

os.environ.setdefault("HF_DATASETS_OFFLINE", "1")  # no runtime downloads, ever
os.environ.setdefault("HF_HUB_OFFLINE", "1")


@pytest.fixture(scope="module")
def licensed(tmp_path_factory):
    folder = tmp_path_factory.mktemp("croissant")
    synthetic.write_recording(folder / "rec" / "sim.mcap", range(20), seed=7, lab="lab_a")
    synthetic.write_recording(folder / "rec" / "real.mcap", range(2), seed=8, source=Source.REAL, n_samples=300,
                              contact_index=150, mass_kg=1.0, mu=0.3, lab="lab_real")
    convert([folder / "rec"], folder / "ds", workers=1, license="CC-BY-4.0")
    return folder / "ds"


def _doc(root):
    return json.loads((root / "croissant.json").read_text())


def test_convert_writes_croissant_inside_the_manifest(licensed):
    assert "croissant.json" in manifest.read_manifest(licensed)
    assert open_dataset(licensed).verify() >= 7  # checksummed like every other file


def test_croissant_describes_tables_units_licence_citation_splits(licensed):
    doc, info = _doc(licensed), open_dataset(licensed).info
    assert doc["conformsTo"] == "http://mlcommons.org/croissant/1.1" and doc["@type"] == "sc:Dataset"
    assert doc["license"] == "CC-BY-4.0" and doc["citeAs"] and doc["creator"]
    dist = {d["@id"]: d for d in doc["distribution"]}
    episodes_file = info["tables"]["episodes"]["files"][0]
    assert dist["episodes-file"]["contentUrl"] == episodes_file
    assert dist["episodes-file"]["sha256"] == manifest.read_manifest(licensed)[episodes_file]
    sets = {r["@id"]: r for r in doc["recordSet"]}
    assert {"episodes", "samples", "windows", "splits"} <= set(sets)
    fields = {f["@id"]: f for r in sets.values() for f in r["field"]}
    assert "unit: m/s" in fields["samples/v_ee_mps"]["description"]
    assert "unit: kg" in fields["episodes/mass_kg"]["description"]
    assert fields["episodes/mass_kg"]["dataType"] == "cr:Float64"
    assert fields["windows/velocity_mps"]["isArray"] and fields["windows/velocity_mps"]["arrayShape"] == "60"
    assert fields["episodes/split"]["references"] == {"field": {"@id": "splits/name"}}
    assert sets["splits"]["dataType"] == "cr:Split"
    assert {d["splits/name"] for d in sets["splits"]["data"]} == set(info["counts"]["episodes_by_split"])
    assert '"fractions"' in sets["splits"]["description"]  # the documented grouping rule


def test_mlcroissant_validates_and_iterates_records(licensed):
    import mlcroissant as mlc

    ds = open_dataset(licensed)
    crd = mlc.Dataset(jsonld=str(licensed / "croissant.json"))  # raises on any validation error
    assert crd.metadata.license == ["CC-BY-4.0"] or crd.metadata.license == "CC-BY-4.0"
    windows = ds.collect(ds.windows()).sort("episode_id")
    got = list(itertools.islice(crd.records(record_set="windows"), 5))
    assert len(got) == 5
    by_id = {r["episode_id"]: r for r in windows.iter_rows(named=True)}
    for rec in got:
        row = by_id[rec["windows/episode_id"].decode()]
        np.testing.assert_array_equal(np.asarray(rec["windows/velocity_mps"], dtype=np.float32),
                                      np.asarray(row["velocity_mps"], dtype=np.float32))
        assert rec["windows/window_start"] == row["window_start"]
    eps = {r["episode_id"]: r for r in ds.collect(ds.episodes()).iter_rows(named=True)}
    for rec in itertools.islice(crd.records(record_set="episodes"), 5):
        row = eps[rec["episodes/episode_id"].decode()]
        assert rec["episodes/mass_kg"] == pytest.approx(row["mass_kg"])
        assert rec["episodes/split"].decode() == row["split"]


def test_hf_datasets_reads_the_windows_table(licensed, tmp_path):
    import datasets

    ds = open_dataset(licensed)
    files = [str(licensed / f) for f in ds.info["tables"]["windows"]["files"]]
    hf = datasets.load_dataset("parquet", data_files=files, split="train", cache_dir=str(tmp_path / "hf"))
    ours = ds.collect(ds.windows())
    assert hf.num_rows == ours.height == ds.info["counts"]["windows"]
    table = hf.with_format("arrow")[:]
    assert table.column("episode_id").to_pylist() == ours["episode_id"].to_list()
    np.testing.assert_array_equal(np.asarray(table.column("velocity_mps").to_pylist(), dtype=np.float32),
                                  np.stack(ours["velocity_mps"].to_numpy()).astype(np.float32))
    assert hf.features["velocity_mps"].length == 60


def test_an_unlicensed_dataset_says_so_in_croissant(tmp_path):
    synthetic.write_recording(tmp_path / "sim.mcap", range(2), seed=1)
    convert([tmp_path / "sim.mcap"], tmp_path / "ds", workers=1)
    doc = _doc(tmp_path / "ds")
    assert doc["license"] == "unspecified" and "LICENCE NOT SPECIFIED" in doc["description"]
