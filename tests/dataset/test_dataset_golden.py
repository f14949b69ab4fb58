"""A dataset of format 1.0 written by an earlier build still loads (tests/golden/dataset-v1.0).

The folder is committed; tests/golden/make_dataset_v1.py regenerates it (only when a new golden
format is frozen, into a new folder).
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from phypush_data.dataset import open_dataset

GOLDEN = Path(__file__).resolve().parents[1] / "golden" / "dataset-v1.0"


@pytest.fixture(scope="module")
def golden():
    if not (GOLDEN / "meta" / "info.json").is_file():
        pytest.fail(f"{GOLDEN} is missing: run tests/golden/make_dataset_v1.py and commit it")
    return open_dataset(GOLDEN, version="1")


def test_golden_is_format_1_0_and_intact(golden):
    assert golden.format_version.startswith("1.0")
    assert golden.verify() == 6


def test_golden_tables_read_with_expected_contents(golden):
    c = golden.info["counts"]
    assert (c["episodes"], c["windows"], c["samples"]) == (10, 8, 1800)
    assert c["episodes_by_domain"] == {"ood_m": 1, "ood_m_mu": 1, "ood_mu": 1, "seen": 7}
    assert c["invalid_reasons"] == {"push_failed": 1, "window_out_of_range": 1}
    eps = golden.episodes().collect()
    real = eps.filter(pl.col("source") == "real")
    assert real["mu_source"].to_list() == ["incline", "incline"]
    assert real["mu_incline_times_s"].to_list()[0] == [0.91, 0.93, 0.90]
    assert (real["split"] == "test").all()
    failed = eps.filter(pl.col("status") == "failed").row(0, named=True)
    assert not failed["valid"] and failed["invalid_reason"] == "push_failed: box_tipped"
    a = golden.arrays()
    assert a["velocity_mps"].shape == (8, 60) and a["has_truth"].sum() == 6
    s = golden.samples().collect()
    assert s.height == 1800 and s["f_net_n"].null_count() == 600
    sim = s.filter(pl.col("f_net_n").is_not_null())
    np.testing.assert_allclose(sim["f_net_n"].to_numpy(),
                               sim.join(eps.select("episode_id", "mass_kg"), on="episode_id")
                               .select(pl.col("mass_kg") * pl.col("a_obj_mps2")).to_series().to_numpy(), atol=1e-9)


def test_golden_torch_view(golden):
    tds = golden.torch()
    batch = next(iter(tds.loader(batch_size=8)))
    assert batch["velocity_mps"].shape == (8, 60)


def test_golden_info_documents_every_column(golden):
    info = json.loads((GOLDEN / "meta" / "info.json").read_text())
    for table in ("episodes", "samples", "windows"):
        for name, feature in info["tables"][table]["features"].items():
            assert {"dtype", "shape", "unit", "frame"} <= set(feature), (table, name)
    assert len(info["sources"]) == 2 and all(len(s["sha256"]) == 64 for s in info["sources"])
