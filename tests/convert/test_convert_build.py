"""Converting a few hundred pushes: counts, splits, checksums, readers, idempotency, appending."""
from __future__ import annotations

import json
import shutil

import duckdb
import numpy as np
import polars as pl
import pyarrow as pa
import pyarrow.dataset as pads
import pyarrow.parquet as pq
import pytest

from phypush_data.convert import synthetic
from phypush_data.convert.build import convert
from phypush_data.convert.config import ConvertConfig
from phypush_data.window import find_contact_index
from phypush_data.dataset import open_dataset
from phypush_data.dataset.splits import DomainRanges
from phypush_data.errors import ChecksumError, DatasetError, InputError
from phypush_data.records import Source

PUSHES_PER_FILE, SEED, SIM_FILES = 100, 7, 3  # as in conftest.py (checked by test_spec_matches_conftest)


def test_spec_matches_conftest(spec):
    assert (spec.pushes_per_file, spec.seed, spec.sim_files) == (PUSHES_PER_FILE, SEED, SIM_FILES)


def expected_domains() -> dict[str, int]:
    """Domains computed straight from the generator's labels (paper ranges)."""
    r = DomainRanges()
    out: dict[str, int] = {}
    for pid in range(SIM_FILES * PUSHES_PER_FILE):
        h, *_ = synthetic.push(pid, seed=SEED)
        m_in = r.mass_seen_kg[0] <= h.labels.mass_kg <= r.mass_seen_kg[1]
        mu_in = r.mu_seen[0] <= h.labels.mu <= r.mu_seen[1]
        d = "seen" if m_in and mu_in else "ood_m" if mu_in else "ood_mu" if m_in else "ood_m_mu"
        out[d] = out.get(d, 0) + 1
    out["seen"] += 4  # the four real pushes: 0.5 kg, μ 0.43
    return out


def test_counts_match_the_sampled_labels(dataset):
    root, report = dataset
    ds = open_dataset(root)
    c = ds.info["counts"]
    assert c["episodes"] == SIM_FILES * PUSHES_PER_FILE + 4 == report.added_episodes
    assert c["windows"] == c["episodes"] and c["invalid"] == 0
    assert c["episodes_by_domain"] == expected_domains()
    eps = ds.episodes().collect()
    assert eps.filter(pl.col("domain") != "seen")["split"].unique().to_list() == ["test"]
    assert eps.filter(pl.col("source") == "real")["split"].unique().to_list() == ["test"]
    seen_sim = eps.filter((pl.col("domain") == "seen") & (pl.col("source") == "sim"))
    assert set(seen_sim["split"].unique()) == {"train", "val", "test"}
    by_split = ds.windows().group_by("split").len().collect()
    assert dict(zip(by_split["split"], by_split["len"])) == c["windows_by_split"]
    assert sum(c["samples"] for _ in [0]) == ds.samples().select(pl.len()).collect().item()


def test_no_push_in_two_splits(dataset):
    ds = open_dataset(dataset[0])
    joined = ds.samples().select("episode_id").join(ds.episodes().select("episode_id", "split"), on="episode_id")
    per_push = joined.group_by("episode_id").agg(pl.col("split").n_unique().alias("n")).collect()
    assert per_push["n"].max() == 1 and per_push.height == ds.info["counts"]["episodes"]
    assert ds.episodes().collect()["episode_id"].is_unique().all()
    splits = {s: set(ds.windows(split=s).collect()["episode_id"]) for s in ("train", "val", "test")}
    assert not (splits["train"] & splits["val"] or splits["train"] & splits["test"] or splits["val"] & splits["test"])


def test_verify_passes_and_a_flipped_byte_is_named(dataset, tmp_path):
    root = tmp_path / "copy"
    shutil.copytree(dataset[0], root)
    assert open_dataset(root).verify() > 5
    victim = root / open_dataset(root).info["tables"]["samples"]["files"][0]
    data = bytearray(victim.read_bytes())
    data[len(data) // 2] ^= 0x01
    victim.write_bytes(bytes(data))
    with pytest.raises(ChecksumError) as err:
        open_dataset(root).verify()
    assert str(victim) in str(err.value) and err.value.path == victim


def test_per_sample_table_opens_in_polars_pyarrow_and_duckdb(dataset):
    root = dataset[0]
    files = sorted((root / "data").rglob("*.parquet"))
    pf = pq.ParquetFile(files[0])
    eps = open_dataset(root).episodes().collect()
    assert pf.num_row_groups == int((eps["data_file"] == "data/chunk-000/file-000.parquet").sum())
    assert pf.schema_arrow.field("v_ee_mps").type == pa.float64()
    assert pf.schema_arrow.field("sample_index").type == pa.int32()
    assert pf.schema_arrow.field("mask_newton").type == pa.bool_()
    t = pads.dataset([str(f) for f in files], format="parquet").to_table()
    lf = pl.scan_parquet([str(f) for f in files])
    schema = lf.collect_schema()
    assert schema["t_s"] == pl.Float64 and schema["t_ns"] == pl.Int64 and schema["mask_coulomb"] == pl.Boolean
    assert lf.select(pl.len()).collect().item() == t.num_rows
    con = duckdb.connect()
    rows = con.execute(f"SELECT count(*), count(DISTINCT episode_id), typeof(any_value(v_ee_mps)), "
                       f"typeof(any_value(mask_newton)) FROM read_parquet('{root}/data/*/*.parquet')").fetchone()
    assert rows == (t.num_rows, open_dataset(root).info["counts"]["episodes"], "DOUBLE", "BOOLEAN")
    # Parquet has no fixed-size list: DuckDB sees FLOAT[] (always 60 long); Arrow readers restore [60]
    win = con.execute(f"SELECT typeof(any_value(velocity_mps)), min(len(velocity_mps)), max(len(velocity_mps)) "
                      f"FROM read_parquet('{root}/windows/*/*.parquet')").fetchone()
    assert win == ("FLOAT[]", 60, 60)
    assert pl.scan_parquet(root / "windows" / "*" / "*.parquet").collect_schema()["velocity_mps"] == pl.Array(pl.Float32, 60)


def test_rerun_is_idempotent_and_appending_bumps_counts(recordings, tmp_path):
    out = tmp_path / "grow"
    first = convert([recordings / "sim-00.mcap"], out, workers=1)
    again = convert([recordings / "sim-00.mcap"], out, workers=1)
    assert again.content_id == first.content_id and again.added_episodes == 0
    assert again.sources[0].status == "already_in_dataset"
    before = open_dataset(out).episodes().collect().select("episode_id", "split")
    grown = convert([recordings / "sim-00.mcap", recordings / "sim-01.mcap"], out, workers=2)
    ds = open_dataset(out)
    assert grown.added_episodes == PUSHES_PER_FILE and ds.info["counts"]["episodes"] == 2 * PUSHES_PER_FILE
    after = ds.episodes().collect().select("episode_id", "split")
    assert before.join(after, on="episode_id", suffix="_new").filter(pl.col("split") != pl.col("split_new")).height == 0
    assert len(ds.info["sources"]) == 2 and len(ds.info["history"]) == 2
    ds.verify()


def test_identical_input_files_are_converted_once(recordings, tmp_path):
    copy = tmp_path / "same.mcap"
    shutil.copy(recordings / "sim-00.mcap", copy)
    report = convert([recordings / "sim-00.mcap", copy], tmp_path / "ds", workers=1)
    assert report.added_episodes == PUSHES_PER_FILE
    assert [s.status for s in report.sources].count("duplicate") == 1


def test_damaged_recordings_are_salvaged_or_skipped(recordings, tmp_path):
    src = (recordings / "sim-01.mcap").read_bytes()
    (tmp_path / "cut.mcap").write_bytes(src[: int(len(src) * 0.6)])
    (tmp_path / "junk.mcap").write_bytes(b"this is not an mcap file at all")
    (tmp_path / "empty.mcap").write_bytes(b"")
    report = convert([tmp_path], tmp_path / "ds", workers=1)
    by_name = {s.name: s for s in report.sources}
    assert by_name["junk.mcap"].status == "skipped" and "MCAP" in by_name["junk.mcap"].reason
    assert by_name["empty.mcap"].status == "skipped"
    cut = by_name["cut.mcap"]
    assert cut.status == "converted" and 0 < cut.n_pushes < PUSHES_PER_FILE and cut.problems
    assert any("salvaged" in w for w in report.warnings) and any("junk.mcap" in w for w in report.warnings)
    ds = open_dataset(tmp_path / "ds")
    assert ds.info["counts"]["episodes"] == cut.n_pushes
    assert ds.info["sources"][0]["problems"]
    ds.verify()


def test_windowless_pushes_are_recorded_with_their_reason(tmp_path):
    synthetic.write_recording(tmp_path / "late.mcap", range(3), seed=1, contact_index=140)
    synthetic.write_recording(tmp_path / "ok.mcap", range(3, 6), seed=1)
    report = convert([tmp_path], tmp_path / "ds", workers=1)
    assert len(report.invalid) == 3 and all(r.startswith("window_out_of_range") for _, r in report.invalid)
    ds = open_dataset(tmp_path / "ds")
    assert ds.info["counts"]["invalid_reasons"] == {"window_out_of_range": 3}
    assert ds.windows().collect().height == 3
    eps = ds.episodes().filter(~pl.col("valid")).collect()
    assert eps["window_start"].null_count() == 3 and eps["invalid_reason"].str.contains("does not fit").all()


def test_window_settings_and_config_files(recordings, tmp_path):
    out = tmp_path / "w50"
    cfg = ConvertConfig(window_length=50, pre_contact=5)
    convert([recordings / "sim-02.mcap"], out, config=cfg, workers=1)
    ds = open_dataset(out)
    assert ds.info["window"]["length"] == 50 and ds.info["window"]["pre_contact"] == 5
    arr = ds.arrays()
    assert arr["velocity_mps"].shape == (PUSHES_PER_FILE, 50)
    eps = ds.episodes().collect()
    assert (eps["window_start"] == eps["contact_index"] - 5).all()
    with pytest.raises(DatasetError, match="settings differ"):
        convert([recordings / "sim-00.mcap"], out, config=ConvertConfig(), workers=1)


def test_config_file_toml_and_json(tmp_path):
    from phypush_data.convert.splits import apply_config, load_config_file

    toml = tmp_path / "s.toml"
    toml.write_text('[splits]\nseed = 3\nmethod = "shuffle"\n[splits.fractions]\ntrain = 0.5\nval = 0.25\n'
                    'test = 0.25\n[window]\nlength = 40\n[smoothing]\nsamples = 5\n')
    cfg = apply_config(ConvertConfig(), load_config_file(toml))
    assert (cfg.splits.seed, cfg.splits.method, cfg.splits.train, cfg.window_length, cfg.smoothing.real_samples) == (
        3, "shuffle", 0.5, 40, 5)
    js = tmp_path / "s.json"
    js.write_text(json.dumps({"seed": 9, "domains": {"mass_seen_kg": [0.1, 1.0]}}))
    cfg = apply_config(ConvertConfig(), load_config_file(js))
    assert cfg.splits.seed == 9 and cfg.splits.domains.mass_seen_kg == (0.1, 1.0)
    js.write_text(json.dumps({"splits": {"sed": 1}}))
    with pytest.raises(InputError, match="sed"):
        apply_config(ConvertConfig(), load_config_file(js), path=js)
    js.write_text(json.dumps({"splits": {"fractions": {"train": 0.9, "val": 0.2, "test": 0.0}}}))
    with pytest.raises(InputError, match="sum to 1"):
        apply_config(ConvertConfig(), load_config_file(js), path=js)


def test_real_pushes_use_the_published_rule_and_smoothing(dataset):
    ds = open_dataset(dataset[0])
    real = ds.episodes().filter(pl.col("source") == "real").collect()
    assert real["contact_event_index"].null_count() == real.height
    assert ((real["contact_index"] - 375).abs() <= 20).all() and (real["smoothing"] == "trailing_mean_3").all()
    samples = ds.samples().filter(pl.col("episode_id").is_in(real["episode_id"].to_list())).collect()
    for eid, contact in zip(real["episode_id"], real["contact_index"]):
        v = samples.filter(pl.col("episode_id") == eid).sort("sample_index")["v_ee_mps"].to_numpy()
        assert find_contact_index(v) == contact
    assert ds.info["window"]["smoothing"]["samples"] == {"sim": 3, "real": 3}  # one rule for every source
    arr = ds.arrays(source="real")
    assert not arr["has_truth"].any() and np.isnan(arr["f_push_n"]).all() and np.isfinite(arr["velocity_mps"]).all()


def test_no_recordings_is_an_input_error(tmp_path):
    with pytest.raises(InputError):
        convert([tmp_path / "missing"], tmp_path / "ds")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="no .mcap"):
        convert([tmp_path / "empty"], tmp_path / "ds")


def test_refuses_to_replace_a_foreign_folder(recordings, tmp_path):
    (tmp_path / "notes").mkdir()
    (tmp_path / "notes" / "important.txt").write_text("keep me")
    with pytest.raises(DatasetError, match="not a PhyPush dataset"):
        convert([recordings / "sim-00.mcap"], tmp_path / "notes", workers=1)
    assert (tmp_path / "notes" / "important.txt").read_text() == "keep me"


def test_real_source_recordings_without_truth(tmp_path):
    synthetic.write_recording(tmp_path / "r.mcap", range(2), source=Source.REAL, n_samples=700, contact_index=300)
    convert([tmp_path / "r.mcap"], tmp_path / "ds", workers=1)
    s = open_dataset(tmp_path / "ds").samples().collect()
    assert s["f_net_n"].null_count() == s.height and s["v_ee_mps"].null_count() == 0
