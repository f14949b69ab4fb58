"""The Dataset API: the contract phypush_model relies on."""
from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import polars as pl
import pytest

from phypush_data.dataset import describe, format_description, open_dataset
from phypush_data.errors import DatasetError, InputError, VersionError
from phypush_data.window import trailing_mean

EPISODE_CONTRACT = ["episode_id", "source", "robot", "object", "surface", "mass_kg", "mu", "mu_source", "domain",
                    "split", "contact_index", "window_start", "valid", "invalid_reason"]
SAMPLE_CONTRACT = {"episode_id": pl.String, "t_s": pl.Float64, "v_ee_mps": pl.Float64, "v_ee_cmd_mps": pl.Float64,
                   "a_ee_mps2": pl.Float64, "v_obj_mps": pl.Float64, "a_obj_mps2": pl.Float64, "f_push_n": pl.Float64,
                   "f_net_n": pl.Float64, "f_fric_n": pl.Float64, "f_norm_n": pl.Float64, "mask_newton": pl.Boolean,
                   "mask_coulomb": pl.Boolean}
WINDOW_LISTS = ["velocity_mps", "a_obj_mps2", "v_obj_mps", "f_push_n", "f_net_n", "f_fric_n", "f_norm_n"]


def test_tables_have_the_contract_columns(small_dataset):
    ds = open_dataset(small_dataset)
    assert isinstance(ds.episodes(), pl.LazyFrame) and isinstance(ds.samples(), pl.LazyFrame)
    assert set(EPISODE_CONTRACT) <= set(ds.episodes().collect_schema().names())
    schema = ds.samples().collect_schema()
    for name, dtype in SAMPLE_CONTRACT.items():
        assert schema[name] == dtype, name
    w = ds.windows().collect_schema()
    for name in WINDOW_LISTS:
        assert w[name] == pl.Array(pl.Float32, 60), name
    for name in ("episode_id", "mass_kg", "mu", "domain", "split"):
        assert name in w
    assert ds.info["format_version"] == "1.2.0"
    assert ds.info["tables"]["samples"]["features"]["v_ee_mps"]["unit"] == "m/s"


def test_windows_filters_by_split_and_domain(small_dataset):
    ds = open_dataset(small_dataset)
    eps = ds.episodes().filter(pl.col("valid")).collect()
    for split in ("train", "val", "test"):
        assert ds.windows(split=split).collect().height == (eps["split"] == split).sum()
    both = ds.windows(split="test", domain=["ood_m", "ood_mu"]).collect()
    assert set(both["domain"]) <= {"ood_m", "ood_mu"} and set(both["split"]) == {"test"}
    assert both.height == eps.filter((pl.col("split") == "test") & pl.col("domain").is_in(["ood_m", "ood_mu"])).height


def test_arrays_and_null_truth_for_real_data(small_dataset):
    ds = open_dataset(small_dataset)
    a = ds.arrays()
    n = ds.info["counts"]["windows"]
    assert a["velocity_mps"].shape == (n, 60) and a["velocity_mps"].dtype == np.float32
    assert a["mask_newton"].dtype == np.bool_ and a["mass_kg"].shape == (n,)
    real = np.array([s == "test" for s in a["split"]]) & ~a["has_truth"]
    assert real.sum() == 3 and np.isnan(a["f_net_n"][~a["has_truth"]]).all() and not a["mask_newton"][real].any()
    win = ds.windows().collect()
    np.testing.assert_array_equal(a["velocity_mps"], np.stack(win["velocity_mps"].to_numpy()).astype(np.float32))
    only = ds.arrays(split="train", signals=["velocity_mps"])
    assert set(only) >= {"velocity_mps", "mass_kg", "mu", "has_truth"} and "f_net_n" not in only
    with pytest.raises(InputError, match="unknown window signal"):
        ds.arrays(signals=["velocity"])


def test_windows_match_samples(small_dataset):
    ds = open_dataset(small_dataset)
    eps = ds.episodes().filter(pl.col("valid") & (pl.col("source") == "sim")).collect().head(5)
    samples = ds.samples().collect()
    win = ds.windows().collect()
    for row in eps.iter_rows(named=True):
        s = samples.filter(pl.col("episode_id") == row["episode_id"]).sort("sample_index")
        w = win.filter(pl.col("episode_id") == row["episode_id"]).row(0, named=True)
        lo = row["window_start"]
        v = s["v_ee_mps"].to_numpy()
        np.testing.assert_allclose(w["velocity_mps"], trailing_mean(v[: lo + 60], 3)[lo:], rtol=1e-6)
        np.testing.assert_allclose(w["f_net_n"], s["f_net_n"].to_numpy()[lo: lo + 60], rtol=1e-5, atol=1e-5)


def test_torch_dataset_and_loaders(small_dataset):
    import torch
    from torch.utils.data import DataLoader

    ds = open_dataset(small_dataset)
    tds = ds.torch(split="test")
    n = ds.windows(split="test").collect().height
    assert len(tds) == n
    one = tds[0]
    assert one["velocity_mps"].shape == (60,) and one["velocity_mps"].dtype == torch.float32
    batches = list(DataLoader(tds, batch_size=7, shuffle=True, collate_fn=tds.collate))
    assert sum(len(b["index"]) for b in batches) == n
    assert sorted(torch.cat([b["index"] for b in batches]).tolist()) == list(range(n))
    fast = list(tds.loader(batch_size=8, shuffle=True, seed=0))
    assert batches[0]["velocity_mps"].shape[1] == 60 and sum(len(b["index"]) for b in fast) == n
    seq = next(iter(tds.loader(batch_size=4)))
    assert torch.equal(seq["velocity_mps"], torch.from_numpy(ds.arrays(split="test")["velocity_mps"][:4]))
    assert tds.episode_ids[int(seq["index"][2])] == ds.windows(split="test").collect()["episode_id"][2]
    with pytest.raises(IndexError):
        tds[n]


def test_importing_the_dataset_package_does_not_load_torch():
    code = ("import sys, phypush_data.dataset, phypush_data.window; "
            "sys.exit(1 if {'torch', 'mujoco'} & set(sys.modules) else 0)")
    assert subprocess.run([sys.executable, "-c", code], timeout=120).returncode == 0


def test_describe_for_inspect(small_dataset):
    d = describe(small_dataset)
    ds = open_dataset(small_dataset)
    assert d["kind"] == "dataset" and d["content_id"] == ds.content_id and len(d["content_id"]) == 16
    assert d["counts"]["episodes_by_split"] == ds.info["counts"]["episodes_by_split"]
    text = format_description(d)
    assert d["content_id"] in text and "train" in text


def _rewrite_info(root, **changes):
    path = root / "meta" / "info.json"
    info = json.loads(path.read_text())
    info.update(changes)
    path.write_text(json.dumps(info))


def test_major_mismatch_fails_with_a_migration_hint(dataset_copy):
    _rewrite_info(dataset_copy, format_version="2.0.0")
    with pytest.raises(VersionError) as err:
        open_dataset(dataset_copy)
    assert "2.0.0" in str(err.value) and "phypush-data convert" in str(err.value)
    with pytest.raises(VersionError, match="reads dataset format 1"):
        open_dataset(dataset_copy, version="2")


def test_newer_minor_loads_and_ignores_unknown_fields(dataset_copy):
    _rewrite_info(dataset_copy, format_version="1.7.3", a_future_field={"x": 1})
    ds = open_dataset(dataset_copy)
    assert ds.format_version == "1.7.3" and ds.windows().collect().height == ds.info["counts"]["windows"]


def test_older_minor_without_a_column_reads_it_as_null(dataset_copy):
    import pyarrow.parquet as pq

    ds = open_dataset(dataset_copy)
    rel = ds.info["tables"]["samples"]["files"][0]
    t = pq.read_table(dataset_copy / rel)
    pq.write_table(t.drop_columns(["x_ee_m"]), dataset_copy / rel)
    s = open_dataset(dataset_copy).samples().collect()
    assert s["x_ee_m"].null_count() == s.height and s.schema["x_ee_m"] == pl.Float64


def test_not_a_dataset_errors(tmp_path):
    with pytest.raises(DatasetError, match="no such dataset"):
        open_dataset(tmp_path / "nope")
    (tmp_path / "meta").mkdir()
    with pytest.raises(DatasetError, match="info.json is missing"):
        open_dataset(tmp_path)
    (tmp_path / "meta" / "info.json").write_text("{not json")
    with pytest.raises(DatasetError, match="malformed JSON"):
        open_dataset(tmp_path)
    (tmp_path / "meta" / "info.json").write_text('{"format": "something-else"}')
    with pytest.raises(DatasetError, match="not a phypush-dataset"):
        open_dataset(tmp_path)


def test_missing_data_file_is_named(dataset_copy):
    ds = open_dataset(dataset_copy)
    victim = dataset_copy / ds.info["tables"]["windows"]["files"][0]
    victim.unlink()
    with pytest.raises(DatasetError) as err:
        ds.windows()
    assert str(victim) in str(err.value)
