"""Recordings and a converted dataset shared by the convert tests (built once per session)."""
from __future__ import annotations

import pytest

from phypush_data.convert import synthetic
from phypush_data.convert.build import convert
from phypush_data.records import Source

SIM_FILES, PUSHES_PER_FILE, SEED = 3, 100, 7


@pytest.fixture(scope="session")
def spec():
    """How the ``recordings`` fixture was made (test modules must not import conftest by name:
    other folders have their own conftest module)."""
    from types import SimpleNamespace

    return SimpleNamespace(sim_files=SIM_FILES, pushes_per_file=PUSHES_PER_FILE, seed=SEED)


@pytest.fixture(scope="session")
def recordings(tmp_path_factory):
    """Three simulated files (300 pushes, paper label ranges) and one real-robot-like file."""
    folder = tmp_path_factory.mktemp("recordings")
    for k in range(SIM_FILES):
        ids = range(k * PUSHES_PER_FILE, (k + 1) * PUSHES_PER_FILE)
        synthetic.write_recording(folder / f"sim-{k:02d}.mcap", ids, seed=SEED)
    synthetic.write_recording(folder / "real-00.mcap", range(4), seed=SEED, source=Source.REAL, n_samples=700,
                              contact_index=375, noise_mps=0.002, mass_kg=0.5, mu=0.43)
    return folder


@pytest.fixture(scope="session")
def dataset(recordings, tmp_path_factory):
    out = tmp_path_factory.mktemp("datasets") / "sim"
    report = convert([recordings], out, workers=2)
    return out, report
