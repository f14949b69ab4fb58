"""The estimator's architecture, outputs and the fused inference path."""
from __future__ import annotations

import math

import pytest
import torch

from phypush_model.config import ModelConfig
from phypush_model.fused import FusedEstimator
from phypush_model.model import PhyPushEstimator, sinusoidal_encoding


def _velocity(n=3, seed=0):
    g = torch.Generator().manual_seed(seed)
    return 0.08 - 0.03 * torch.rand(n, 60, generator=g)


def test_paper_model_has_about_200k_parameters():
    n = PhyPushEstimator().num_parameters()
    assert 195_000 < n < 205_000


def test_outputs_shapes_and_ranges():
    torch.manual_seed(0)
    model = PhyPushEstimator().eval()
    out = model(_velocity(5))
    assert out.mass_kg.shape == (5,) and out.mu.shape == (5,)
    assert out.attn_mass.shape == (5, 60) and out.attn_mu.shape == (5, 60)
    assert (out.mass_kg > 0).all() and ((out.mu > 0) & (out.mu < 1)).all()
    torch.testing.assert_close(out.attn_mass.sum(1), torch.ones(5))
    torch.testing.assert_close(out.attn_mu.sum(1), torch.ones(5))


def test_sinusoidal_encoding_values():
    pe = sinusoidal_encoding(60, 64)
    assert pe.shape == (60, 64)
    assert pe[0, 0] == 0 and pe[0, 1] == 1
    assert pe[5, 2].item() == pytest.approx(math.sin(5 / 10000 ** (2 / 64)), abs=1e-6)
    assert pe[5, 3].item() == pytest.approx(math.cos(5 / 10000 ** (2 / 64)), abs=1e-6)


def test_mass_head_is_two_times_softplus():
    model = PhyPushEstimator().eval()
    with torch.no_grad():
        model.mass.head[2].weight.zero_()
        model.mass.head[2].bias.fill_(0.0)
        model.friction.head[2].weight.zero_()
        model.friction.head[2].bias.fill_(0.0)
    out = model(_velocity(2))
    torch.testing.assert_close(out.mass_kg, torch.full((2,), 2.0 * math.log(2.0)))
    torch.testing.assert_close(out.mu, torch.full((2,), 0.5))


def test_sharpness_scales_the_learned_query():
    torch.manual_seed(1)
    model = PhyPushEstimator().eval()
    h = torch.randn(2, 60, 64)
    pool = model.mass.pool
    _, alpha5 = pool(h)
    pool.sharpness = 1.0
    _, alpha1 = pool(h)
    assert not torch.allclose(alpha5, alpha1)


@pytest.mark.parametrize("targets", ["mass", "mu"])
def test_single_property_models(targets):
    model = PhyPushEstimator(ModelConfig(targets=targets)).eval()
    out = model(_velocity(2))
    if targets == "mass":
        assert model.friction is None and torch.isnan(out.mu).all() and torch.isfinite(out.mass_kg).all()
    else:
        assert model.mass is None and torch.isnan(out.mass_kg).all() and torch.isfinite(out.mu).all()


def test_dropout_only_in_training():
    torch.manual_seed(2)
    model = PhyPushEstimator()
    x = _velocity(4)
    model.eval()
    torch.testing.assert_close(model(x).mass_kg, model(x).mass_kg)
    model.train()
    assert not torch.allclose(model(x).mass_kg, model(x).mass_kg)


def test_predict_in_chunks_matches_forward_and_keeps_mode():
    model = PhyPushEstimator()
    model.train()
    x = _velocity(7)
    out = model.predict(x, batch_size=3)
    assert model.training
    model.eval()
    torch.testing.assert_close(out.mass_kg, model(x).mass_kg)


@pytest.mark.parametrize("targets", ["both", "mass", "mu"])
def test_fused_path_matches_eager(targets):
    torch.manual_seed(3)
    model = PhyPushEstimator(ModelConfig(targets=targets)).eval()
    # make the heads non-trivial so a folding mistake would show
    with torch.no_grad():
        for p in model.parameters():
            p.add_(0.05 * torch.randn_like(p))
    fused = FusedEstimator(model)
    x = _velocity(6, seed=4)
    with torch.inference_mode():
        a, b = model(x), fused(x)
        a1, b1 = model(x[:1]), fused(x[:1])
    for want, got in ((a, b), (a1, b1)):
        for w, g in zip(want, got):
            torch.testing.assert_close(g, w, atol=1e-5, rtol=1e-5, equal_nan=True)


def test_fused_plain_encoder_matches_too():
    torch.manual_seed(5)
    model = PhyPushEstimator().eval()
    fused = FusedEstimator(model)
    fused.native = False
    with torch.inference_mode():
        torch.testing.assert_close(fused(_velocity(3)).mu, model(_velocity(3)).mu, atol=1e-5, rtol=1e-5)
