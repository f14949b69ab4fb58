"""data.py: windows -> tensors, from the synthetic stand-in and from a real dataset folder."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import polars as pl
import pytest

from phypush_data.errors import DatasetError
from phypush_model.data import load_windows, training_sets, windows_to_set

GOLDEN = Path(__file__).resolve().parents[1] / "golden" / "dataset-v1.0"


def test_windows_to_tensors(synthetic_dataset):
    ws = load_windows(synthetic_dataset)
    frame = synthetic_dataset.frame
    assert ws.n == frame.height and ws.batch.velocity_mps.shape == (frame.height, 60)
    assert ws.batch.has_forces
    np.testing.assert_allclose(ws.batch.f_fric_n.numpy(), frame["f_fric_n"].to_numpy())
    np.testing.assert_allclose(ws.labels()[0], frame["mass_kg"].to_numpy(), rtol=1e-6)
    assert set(ws.domain) == {"seen", "ood_m", "ood_mu", "ood_m_mu"}


def test_training_sets_are_seen_train_and_val(synthetic_dataset):
    train, val = training_sets(synthetic_dataset)
    assert set(train.domain) == {"seen"} and set(train.split) == {"train"}
    assert set(val.split) == {"val"}
    assert train.labels()[0].max() <= 2.0 and train.labels()[1].max() <= 0.5


def test_null_signals_become_none(real_like_dataset):
    ws = load_windows(real_like_dataset)
    assert not ws.batch.has_forces and ws.batch.f_push_n is None


def test_list_columns_are_accepted():
    frame = pl.DataFrame({"episode_id": ["a"], "mass_kg": [1.0], "mu": [0.3], "domain": ["seen"],
                          "split": ["train"], "velocity_mps": [[0.08] * 60]})
    ws = windows_to_set(frame)
    assert ws.batch.velocity_mps.shape == (1, 60) and ws.source[0] == "sim"


def test_bad_windows():
    frame = pl.DataFrame({"mass_kg": [1.0], "mu": [0.3], "velocity_mps": [[0.08] * 59]})
    with pytest.raises(DatasetError):
        windows_to_set(frame)
    with pytest.raises(DatasetError):
        load_windows("/nonexistent/dataset")


@pytest.mark.skipif(not GOLDEN.is_dir(), reason="golden dataset not present")
def test_reads_a_real_dataset_folder():
    ws = load_windows(GOLDEN)
    assert ws.n == 8 and ws.batch.velocity_mps.shape == (8, 60)
    real = ws.source == "real"
    assert real.sum() == 2 and np.isnan(ws.signal("f_push_n")[real]).all()
    assert np.isfinite(ws.signal("f_push_n")[~real]).all()
