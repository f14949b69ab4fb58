"""Mass is visible in the EE velocity alone: at a fixed μ the contact dip deepens with mass, and
two pushes that differ only in mass give windows that differ measurably against the real robot's
velocity noise (σ ≈ 2.2 mm/s, facts §5).

Measured (1.0 vs 1.5 kg, μ = 0.4): Panda scene max |Δv| 7.8 mm/s, RMS 3.7 mm/s over the 60-sample
window (matched-filter SNR ‖Δv‖/σ ≈ 13); slider/planar max 4.3 mm/s, RMS 2.0 mm/s (SNR ≈ 7)."""
from __future__ import annotations

import functools

import numpy as np
import pytest

from phypush_data.sim.push import PushConfig, PushParams, simulate_pushes
from phypush_data.sim.scene import ContactMode, SceneKind

MASSES = (0.2, 0.6, 1.0, 1.5, 2.0, 2.5, 3.0)
CASES = [(SceneKind.PANDA, ContactMode.CONTACT), (SceneKind.SLIDER, ContactMode.PLANAR)]
IDS = ["panda-contact", "slider-planar"]


@functools.cache
def mass_sweep(scene: SceneKind, contact: ContactMode, mu: float):
    params = [PushParams(i, m, mu) for i, m in enumerate(MASSES)]
    return simulate_pushes(PushConfig(scene=scene, contact=contact), params, nthread=2)


def dip_mps(push) -> float:
    v, c = push.ee.linear_velocity_mps[:, 1], push.contact_index
    return float(v[c - 10:c].mean() - v[c:c + 30].min())


def model_window(push) -> np.ndarray:
    c = push.contact_index
    return push.ee.linear_velocity_mps[c - 3:c + 57, 1]


@pytest.mark.parametrize(("scene", "contact"), CASES, ids=IDS)
@pytest.mark.parametrize("mu", [0.15, 0.4, 0.7])
def test_dip_grows_monotonically_with_mass(scene, contact, mu):
    pushes = mass_sweep(scene, contact, mu)
    assert all(p.ok for p in pushes)
    dips = np.array([dip_mps(p) for p in pushes])
    assert (np.diff(dips) > 0).all(), dips
    assert dips[-1] > 4 * dips[0]


@pytest.mark.parametrize(("scene", "contact"), CASES, ids=IDS)
def test_pushes_differing_only_in_mass_give_different_windows(scene, contact):
    # 1.0 kg vs 1.5 kg at μ = 0.4, same cube position
    a, b = mass_sweep(scene, contact, 0.4)[2:4]
    assert a.contact_index == b.contact_index
    diff = model_window(a) - model_window(b)
    noise_mps = 2.2e-3
    assert np.abs(diff).max() > 1.5 * noise_mps
    assert np.linalg.norm(diff) / noise_mps > 5  # detectable in one push by a matched filter
