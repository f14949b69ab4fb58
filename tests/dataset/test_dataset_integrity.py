"""Manifest, verify, content id, stats and card."""
from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest

from phypush_data.dataset import content_id, open_dataset, verify
from phypush_data.dataset.manifest import read_manifest
from phypush_data.dataset.stats import QUANTILES, Summary
from phypush_data.errors import ChecksumError, DatasetError


def test_manifest_lists_every_file_and_sha256sum_agrees(small_dataset):
    entries = read_manifest(small_dataset)
    files = sorted(p.relative_to(small_dataset).as_posix() for p in small_dataset.rglob("*") if p.is_file())
    assert sorted(entries) == [f for f in files if f != "manifest.sha256"]
    assert {"README.md", "meta/info.json", "meta/stats.json"} <= set(entries)
    out = subprocess.run(["sha256sum", "-c", "--quiet", "manifest.sha256"], cwd=small_dataset, capture_output=True)
    assert out.returncode == 0, out.stdout + out.stderr


def test_every_kind_of_damage_names_the_file(dataset_copy):
    assert verify(dataset_copy) == len(read_manifest(dataset_copy))
    info = dataset_copy / "meta" / "info.json"
    info.write_text(info.read_text().replace('"license"', '"licence"'))
    with pytest.raises(ChecksumError) as err:
        verify(dataset_copy)
    assert err.value.path == info


def test_missing_and_unlisted_files(dataset_copy):
    (dataset_copy / "notes.txt").write_text("x")
    with pytest.raises(ChecksumError, match="not listed") as err:
        verify(dataset_copy)
    assert err.value.path.name == "notes.txt"
    (dataset_copy / "notes.txt").unlink()
    (dataset_copy / "meta" / "stats.json").unlink()
    with pytest.raises(ChecksumError, match="missing"):
        verify(dataset_copy)
    (dataset_copy / "manifest.sha256").unlink()
    with pytest.raises(DatasetError, match="manifest.sha256 is missing"):
        verify(dataset_copy)


def test_content_id_is_the_content_manifest_hash(small_dataset, dataset_copy):
    assert content_id(small_dataset) == content_id(dataset_copy) == open_dataset(small_dataset).content_id
    m = dataset_copy / "manifest.sha256"
    m.write_text(m.read_text().replace("README.md", "README.MD"))  # the card is not content (format 1.2)
    assert content_id(dataset_copy) == content_id(small_dataset)
    c = dataset_copy / "meta" / "content.sha256"
    text = c.read_text()
    c.write_text(("0" if text[0] != "0" else "1") + text[1:])
    assert content_id(dataset_copy) != content_id(small_dataset)
    with pytest.raises(ChecksumError):
        verify(dataset_copy)


def test_stats_describe_every_feature(small_dataset):
    ds = open_dataset(small_dataset)
    stats = json.loads((small_dataset / "meta" / "stats.json").read_text())
    v = stats["samples"]["v_ee_mps"]
    s = ds.samples().select("v_ee_mps").collect()["v_ee_mps"].to_numpy()
    assert v["count"] == len(s) and v["min"] == pytest.approx(s.min()) and v["max"] == pytest.approx(s.max())
    assert v["mean"] == pytest.approx(s.mean()) and v["std"] == pytest.approx(s.std())
    assert stats["samples"]["f_net_n"]["null_count"] == 3 * 700  # the real pushes
    assert set(stats["windows"]) >= {"velocity_mps", "f_net_n", "mask_newton"}
    assert stats["episodes"]["mass_kg"]["count"] == ds.info["counts"]["episodes"]
    assert list(v["quantiles"]) == [f"q{round(q * 100):02d}" for q in QUANTILES]


def test_summaries_merge_exactly():
    rng = np.random.default_rng(0)
    x = rng.normal(3.0, 2.0, 10_001)
    parts = [Summary.of(c) for c in np.array_split(x, 7)]
    total = parts[0]
    for p in parts[1:]:
        total = total.merge(p)
    whole = Summary.of(x)
    d = total.to_dict()
    assert d["count"] == x.size and d["mean"] == pytest.approx(x.mean()) and d["std"] == pytest.approx(x.std())
    assert d["quantiles"]["q50"] == pytest.approx(np.median(x), abs=0.05)
    assert whole.to_dict()["min"] == d["min"]
    assert Summary.of(np.array([np.nan, 1.0]), null_count=2).to_dict()["null_count"] == 3
    assert Summary.of(np.array([])).to_dict()["mean"] is None


def test_card_is_generated(small_dataset):
    card = (small_dataset / "README.md").read_text()
    ds = open_dataset(small_dataset)
    assert f"{ds.info['counts']['episodes']} pushes" in card
    assert "Licence: unspecified" in card and "open_dataset" in card and "| `v_ee_mps` |" in card
    assert "\\|a_obj_mps2\\|" in card  # pipes in descriptions are escaped for the table
