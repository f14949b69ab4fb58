"""Issue 13 item 2: `phypush-data export lerobot` writes a LeRobot v3 dataset that LeRobot's tools read,
and `phypush-data import lerobot` reads it back."""
from __future__ import annotations

import json
import os

import numpy as np
import polars as pl
import pyarrow.parquet as pq
import pytest

from phypush_cli.data import main
from phypush_data import open_dataset
from phypush_data.convert import synthetic
from phypush_data.convert.build import convert
from phypush_data.errors import DatasetError, InputError
from phypush_data.export import export_lerobot, import_lerobot
from phypush_data.records import Source

os.environ.setdefault("HF_DATASETS_OFFLINE", "1")  # no runtime downloads, ever
os.environ.setdefault("HF_HUB_OFFLINE", "1")

SAMPLE_SIGNALS = ("x_ee_m", "v_ee_mps", "v_ee_cmd_mps", "v_obj_mps", "a_obj_mps2", "f_push_n", "f_fric_n",
                  "f_norm_n", "f_net_n")


@pytest.fixture(scope="module")
def sim_dataset(tmp_path_factory):
    folder = tmp_path_factory.mktemp("lerobot-src")
    synthetic.write_recording(folder / "rec" / "sim.mcap", range(14), seed=5, lab="lab_a")
    convert([folder / "rec"], folder / "ds", workers=1, license="CC-BY-4.0")
    return folder / "ds"


@pytest.fixture(scope="module")
def exported(sim_dataset, tmp_path_factory):
    out = tmp_path_factory.mktemp("lerobot-out") / "export"
    report = export_lerobot(sim_dataset, out)
    return out, report


def _samples_in_export_order(ds, export_root):
    """The dataset's samples in the export's episode order (episode_index of meta/episodes)."""
    eps = pl.read_parquet(export_root / "meta/episodes/chunk-000/file-000.parquet").select("episode_index",
                                                                                         "episode_id")
    return (ds.collect(ds.samples()).join(eps, on="episode_id").sort("episode_index", "sample_index"))


def test_layout_is_lerobot_v3(exported, sim_dataset):
    out, report = exported
    info = json.loads((out / "meta/info.json").read_text())
    assert info["codebase_version"] == "v3.0" and info["fps"] == 100
    assert info["data_path"] == "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
    assert info["total_episodes"] == 14 == report.episodes and info["total_frames"] == 14 * 150 == report.frames
    f = info["features"]
    assert f["observation.state"] == {"dtype": "float32", "shape": [2], "names": ["v_ee_mps", "v_ee_cmd_mps"]}
    assert f["mass_kg"]["shape"] == [1] and f["mu"]["dtype"] == "float32"
    assert {"sim.v_obj_mps", "sim.f_push_n", "sim.f_net_n", "action"} <= set(f)
    for key in ("timestamp", "frame_index", "episode_index", "index", "task_index"):
        assert key in f
    starts = sorted(int(r.split(":")[0]) for r in info["splits"].values())
    assert starts[0] == 0 and info["splits"]  # every split is one "start:end" range of episodes
    import pandas as pd

    tasks = pd.read_parquet(out / "meta/tasks.parquet")
    assert tasks.index.name == "task" and list(tasks["task_index"]) == [0]
    eps = pq.read_table(out / "meta/episodes/chunk-000/file-000.parquet").to_pylist()
    assert [e["episode_index"] for e in eps] == list(range(14))
    assert all(e["length"] == 150 and e["dataset_to_index"] - e["dataset_from_index"] == 150 for e in eps)
    assert all(e["stats/observation.state/count"] == [150] and len(e["stats/observation.state/mean"]) == 2
               for e in eps)
    truth = open_dataset(sim_dataset).episodes().collect()
    by_id = {r["episode_id"]: r for r in truth.iter_rows(named=True)}
    for e in eps:  # labels are episode metadata, exactly
        assert e["mass_kg"] == by_id[e["episode_id"]]["mass_kg"] and e["mu"] == by_id[e["episode_id"]]["mu"]
    stats = json.loads((out / "meta/stats.json").read_text())
    assert set(stats) == set(f) and {"min", "max", "mean", "std", "count", "q01", "q99"} <= set(stats["mass_kg"])
    assert stats["timestamp"]["count"] == [14 * 150]
    data = pq.ParquetFile(out / "data/chunk-000/file-000.parquet")
    assert data.metadata.num_row_groups == 14  # one row group per episode, as LeRobot writes
    phypush = json.loads((out / "meta/phypush.json").read_text())
    assert phypush["source"]["content_id"] == open_dataset(sim_dataset).content_id
    assert phypush["features"]["observation.state"]["unit"] == "m/s" and phypush["license"] == "CC-BY-4.0"


def test_lerobot_doctor_reports_no_errors(exported):
    from lerobot_doctor.dataset_loader import load_local
    from lerobot_doctor.runner import Severity, run_checks

    out, _ = exported
    report = run_checks(load_local(out))
    assert report.format_version == "v3" and report.codebase_version == "v3.0"
    fails = [f"{r.name}: {m.message}" for r in report.results for m in r.messages if m.severity is Severity.FAIL]
    assert not fails, fails


def test_hf_datasets_loads_the_data_files_with_equal_frames(exported, sim_dataset, tmp_path):
    import datasets

    out, _ = exported
    files = sorted(str(p) for p in (out / "data").rglob("*.parquet"))
    hf = datasets.load_dataset("parquet", data_files=files, split="train", cache_dir=str(tmp_path / "hf"))
    table = hf.with_format("arrow")[:]
    assert table.num_rows == 14 * 150
    samples = _samples_in_export_order(open_dataset(sim_dataset), out)
    state = np.asarray(table.column("observation.state").to_pylist(), dtype=np.float32)
    np.testing.assert_array_equal(state[:, 0], samples["v_ee_mps"].to_numpy().astype(np.float32))
    np.testing.assert_array_equal(state[:, 1], samples["v_ee_cmd_mps"].to_numpy().astype(np.float32))
    np.testing.assert_array_equal(np.asarray(table.column("sim.f_push_n")),
                                  samples["f_push_n"].to_numpy().astype(np.float32))
    np.testing.assert_array_equal(np.asarray(table.column("frame_index")), samples["sample_index"].to_numpy())
    np.testing.assert_array_equal(np.asarray(table.column("index")), np.arange(14 * 150))


def test_round_trip_export_import_convert(exported, sim_dataset, tmp_path):
    out, _ = exported
    report = import_lerobot(out, tmp_path / "rec")
    assert report.pushes == 14 and report.frames == 14 * 150
    convert([tmp_path / "rec"], tmp_path / "back", workers=1, license="CC-BY-4.0")
    a, b = open_dataset(sim_dataset), open_dataset(tmp_path / "back")
    ea, eb = (d.collect(d.episodes()).sort("push_id") for d in (a, b))
    assert ea.height == eb.height == 14
    labels = ["push_id", "mass_kg", "mu", "mass_source", "mu_source", "object", "surface", "lab", "source",
              "robot", "status", "seed", "n_samples", "valid", "contact_index", "window_start", "domain"]
    assert ea.select(labels).equals(eb.select(labels))
    sa, sb = ((d.collect(d.samples()).join(e.select("episode_id", "push_id"), on="episode_id")
               .sort("push_id", "sample_index")) for d, e in ((a, ea), (b, eb)))
    assert sa.height == sb.height
    for col in SAMPLE_SIGNALS:  # frames are float32 in LeRobot: equal to float32 precision
        np.testing.assert_array_equal(sb[col].to_numpy(), sa[col].to_numpy().astype(np.float32).astype(np.float64))
    np.testing.assert_allclose(sb["t_s"].to_numpy(), sa["t_s"].to_numpy(), atol=1e-6)


def test_unlicensed_export_is_refused_in_one_line(tmp_path, capsys):
    synthetic.write_recording(tmp_path / "sim.mcap", range(2), seed=1)
    convert([tmp_path / "sim.mcap"], tmp_path / "ds", workers=1)  # licence left unspecified
    assert main(["export", "lerobot", str(tmp_path / "ds"), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "licence" in err and "--license" in err
    assert not (tmp_path / "out").exists()
    assert main(["export", "lerobot", str(tmp_path / "ds"), "--out", str(tmp_path / "out"),
                 "--license", "CC0-1.0", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["license"] == "CC0-1.0"
    assert json.loads((tmp_path / "out/meta/phypush.json").read_text())["license"] == "CC0-1.0"


def test_export_replaces_only_an_earlier_export(exported, tmp_path, sim_dataset):
    other = tmp_path / "notes"
    other.mkdir()
    (other / "keep.txt").write_text("mine")
    with pytest.raises(InputError, match="not a PhyPush LeRobot export"):
        export_lerobot(sim_dataset, other)
    assert (other / "keep.txt").read_text() == "mine"
    out = tmp_path / "again"
    export_lerobot(sim_dataset, out)
    with pytest.raises(InputError, match="--overwrite"):
        export_lerobot(sim_dataset, out)
    export_lerobot(sim_dataset, out, overwrite=True)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temp folders left


def test_mixed_sim_and_real_leaves_out_sim_only_signals(tmp_path):
    synthetic.write_recording(tmp_path / "rec" / "sim.mcap", range(3), seed=2)
    synthetic.write_recording(tmp_path / "rec" / "real.mcap", range(2), seed=3, source=Source.REAL, n_samples=300,
                              contact_index=150, mass_kg=1.0, mu=0.3)
    convert([tmp_path / "rec"], tmp_path / "ds", workers=1, license="CC-BY-4.0")
    report = export_lerobot(tmp_path / "ds", tmp_path / "out")
    assert report.episodes == 5 and report.frames == 3 * 150 + 2 * 300
    assert set(report.omitted_signals) == {"sim.v_obj_mps", "sim.a_obj_mps2", "sim.f_push_n", "sim.f_fric_n",
                                           "sim.f_norm_n", "sim.f_net_n"}
    info = json.loads((tmp_path / "out/meta/info.json").read_text())
    assert not [k for k in info["features"] if k.startswith("sim.")]
    assert len(import_lerobot(tmp_path / "out", tmp_path / "back").recordings) == 2


def test_import_refuses_a_folder_that_is_not_an_export(sim_dataset, tmp_path):
    with pytest.raises(DatasetError, match="not a LeRobot dataset"):
        import_lerobot(sim_dataset, tmp_path / "rec")


def test_cli_import_converts_with_the_exports_licence(exported, tmp_path, capsys):
    out, _ = exported
    capsys.readouterr()
    assert main(["import", "lerobot", str(out), "--out", str(tmp_path / "rec"), "--dataset", str(tmp_path / "ds"),
                 "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["pushes"] == 14 and report["dataset"]["episodes"] == 14
    assert open_dataset(tmp_path / "ds").info["license"] == "CC-BY-4.0"
    assert main(["import", "lerobot", str(out), "--out", str(tmp_path / "rec")]) == 2  # no silent overwrite
    assert "\n" not in capsys.readouterr().err.strip()


def test_import_of_a_damaged_export_is_one_line(exported, tmp_path, capsys):
    import shutil

    out, _ = exported
    bad = tmp_path / "bad"
    shutil.copytree(out, bad)
    path = bad / "meta/episodes/chunk-000/file-000.parquet"
    table = pq.read_table(path)
    table = table.set_column(table.column_names.index("source"), "source",
                             pl.Series(["martian"] * table.num_rows).to_arrow())
    pq.write_table(table, path)
    capsys.readouterr()
    assert main(["import", "lerobot", str(bad), "--out", str(tmp_path / "rec")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "malformed" in err and "martian" in err
    assert not list((tmp_path / "rec").glob("*.mcap")) and not list((tmp_path / "rec").glob(".*"))
    (bad / "data/chunk-000/file-000.parquet").write_bytes(b"PAR1 not parquet")
    assert main(["import", "lerobot", str(bad), "--out", str(tmp_path / "rec")]) == 2
    assert "cannot read data/chunk-000/file-000.parquet" in capsys.readouterr().err
