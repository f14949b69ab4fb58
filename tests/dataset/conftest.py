"""A small converted dataset shared by the dataset tests (built once per session)."""
from __future__ import annotations

import pytest

from phypush_data.convert import synthetic
from phypush_data.convert.build import convert
from phypush_data.records import Source


@pytest.fixture(scope="session")
def small_recordings(tmp_path_factory):
    folder = tmp_path_factory.mktemp("ds-recordings")
    synthetic.write_recording(folder / "lab-a.mcap", range(60), seed=11, lab="lab_a")
    synthetic.write_recording(folder / "lab-b.mcap", range(40), seed=12, lab="lab_b")
    synthetic.write_recording(folder / "real.mcap", range(3), seed=13, source=Source.REAL, n_samples=700,
                              contact_index=375, noise_mps=0.002, mass_kg=1.0, mu=0.3, lab="lab_real")
    return folder


@pytest.fixture(scope="session")
def small_dataset(small_recordings, tmp_path_factory):
    out = tmp_path_factory.mktemp("ds") / "small"
    convert([small_recordings / "lab-a.mcap", small_recordings / "real.mcap"], out, workers=1)
    return out


@pytest.fixture()
def dataset_copy(small_dataset, tmp_path):
    """A private copy that a test may damage."""
    import shutil

    dst = tmp_path / "copy"
    shutil.copytree(small_dataset, dst)
    return dst
