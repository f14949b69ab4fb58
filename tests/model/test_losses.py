"""Each loss term against hand-computed values; masks; the gamma(E) schedule."""
from __future__ import annotations

import math

import pytest
import torch

from phypush_model.batch import WindowBatch
from phypush_model.config import LossConfig
from phypush_model.losses import (acc_term, compute_loss, data_term, fric_mask, fric_term, gamma,
                                  joint_term, masked_l1, net_mask, net_term)
from phypush_model.model import EstimatorOutput

T = 4  # tiny windows: first half = samples 0, 1; second half = samples 2, 3
G = 9.81


def _out(mass, mu):
    mass, mu = torch.tensor(mass, dtype=torch.float64), torch.tensor(mu, dtype=torch.float64)
    return EstimatorOutput(mass, mu, torch.zeros(len(mass), T), torch.zeros(len(mass), T))


def _batch(**kw) -> WindowBatch:
    n = len(kw["mass_kg"])
    full = {"velocity_mps": torch.full((n, T), 0.08), "v_obj_mps": torch.full((n, T), 0.08),
            "a_obj_mps2": torch.zeros(n, T), "f_push_n": torch.zeros(n, T), "f_net_n": torch.zeros(n, T),
            "f_fric_n": torch.zeros(n, T), "f_norm_n": torch.zeros(n, T)}
    full.update(kw)
    return WindowBatch(**{k: torch.as_tensor(v, dtype=torch.float64) for k, v in full.items()})


# ------------------------------------------------------------------ masks

def test_net_mask_first_half_and_threshold():
    a = torch.tensor([[0.5, -0.31, 0.9, 0.9], [0.3, 0.29, 5.0, -5.0]])
    assert net_mask(a, 0.3).tolist() == [[True, True, False, False], [False, False, False, False]]


def test_fric_mask_second_half_and_threshold():
    v = torch.tensor([[0.5, 0.5, 0.02, 0.005], [0.0, 0.0, -0.011, 0.01]])
    assert fric_mask(v, 0.01).tolist() == [[False, False, True, False], [False, False, True, False]]


def test_masked_l1_averages_over_all_active_frames_of_the_batch():
    r = torch.tensor([[1.0, -2.0], [3.0, 100.0]])
    m = torch.tensor([[True, True], [True, False]])
    assert masked_l1(r, m).item() == pytest.approx((1 + 2 + 3) / 3)
    assert masked_l1(r, torch.zeros_like(m)).item() == 0.0  # nothing active: 0, not NaN


# ------------------------------------------------------------------ gamma(E)

@pytest.mark.parametrize("epoch, want", [(0, 0.0), (299, 0.0), (300, 0.0), (301, 1 / 600), (600, 0.5),
                                         (900, 1.0), (999, 1.0)])
def test_gamma_paper_schedule(epoch, want):
    assert gamma(epoch, start=300, ramp=600) == pytest.approx(want)


def test_anneal_scales_with_epoch_count():
    cfg = LossConfig()
    assert cfg.anneal_epochs(1000) == (300, 600)
    assert cfg.anneal_epochs(100) == (30, 60)
    assert cfg.anneal_epochs(1) == (0, 1)


# ------------------------------------------------------------------ terms by hand

def test_data_term_log1p_mse():
    pred, true = torch.tensor([1.0, 0.5]), torch.tensor([0.5, 0.5])
    want = ((math.log(2.0) - math.log(1.5)) ** 2 + 0.0) / 2
    assert data_term(pred, true).item() == pytest.approx(want)


def test_net_term_by_hand():
    # two pushes; only first-half frames with |a| > 0.3 count
    a = torch.tensor([[1.0, 2.0, 9.0, 9.0], [0.1, 0.5, 9.0, 9.0]])
    f_net = torch.tensor([[2.0, 3.0, 0.0, 0.0], [7.0, 1.0, 0.0, 0.0]])
    m_hat = torch.tensor([1.5, 4.0])
    # active: (0,0): |2 - 1.5| = 0.5; (0,1): |3 - 3| = 0; (1,1): |1 - 2| = 1  -> mean 0.5
    assert net_term(m_hat, a, f_net, net_mask(a)).item() == pytest.approx(0.5)


def test_fric_term_by_hand():
    v = torch.tensor([[0.08, 0.08, 0.08, 0.0]])
    f_fric = torch.tensor([[0.0, 0.0, 3.0, 50.0]])
    f_norm = torch.tensor([[0.0, 0.0, 10.0, 10.0]])
    # only (0, 2) active: |3 - 0.2 * 10| = 1
    assert fric_term(torch.tensor([0.2]), f_fric, f_norm, fric_mask(v)).item() == pytest.approx(1.0)


def test_joint_term_by_hand():
    mask = torch.tensor([[False, False, True, True]])
    f_fric = torch.tensor([[0.0, 0.0, 5.0, 6.0]])
    # mu m g = 0.5 * 1.0 * 9.81 = 4.905 -> |5 - 4.905|, |6 - 4.905|
    want = (abs(5 - 4.905) + abs(6 - 4.905)) / 2
    assert joint_term(torch.tensor([1.0]), torch.tensor([0.5]), f_fric, mask, G).item() == pytest.approx(want)


def test_acc_term_by_hand():
    mask = torch.tensor([[False, False, True, False]])
    a = torch.tensor([[0.0, 0.0, 1.0, 0.0]])
    f_push = torch.tensor([[0.0, 0.0, 10.0, 0.0]])
    # m = 2, mu = 0.25: (10 - 0.25 * 2 * 9.81) / 2 = 2.5475 -> |1 - 2.5475|
    want = abs(1.0 - (10 - 0.25 * 2 * G) / 2)
    assert acc_term(torch.tensor([2.0]), torch.tensor([0.25]), a, f_push, mask, G).item() == pytest.approx(want)


# ------------------------------------------------------------------ the named losses

def _physics_batch():
    return _batch(mass_kg=[2.0], mu=[0.25],
                  a_obj_mps2=[[1.0, 0.2, 0.0, 0.0]], f_net_n=[[1.0, 0.0, 0.0, 0.0]],
                  f_fric_n=[[0.0, 0.0, 5.0, 5.0]], f_norm_n=[[0.0, 0.0, 20.0, 20.0]],
                  f_push_n=[[0.0, 0.0, 10.0, 10.0]])


def test_force_loss_combines_terms_with_paper_constants():
    b, out = _physics_batch(), _out([1.5], [0.3])
    l_net = abs(1.0 - 1.5 * 1.0)  # 0.5 (only frame 0 passes the 0.3 m/s^2 mask)
    l_fric = abs(5.0 - 0.3 * 20.0)  # 1.0
    parts = compute_loss("force", out, b, LossConfig())
    assert parts.terms["net"].item() == pytest.approx(l_net)
    assert parts.terms["fric"].item() == pytest.approx(l_fric)
    assert parts.total.item() == pytest.approx(10 * (7.5 * l_net + 1.0 * l_fric))


@pytest.mark.parametrize("name, term", [("force_joint", "joint"), ("force_acc", "acc")])
def test_annealed_terms_scale_with_gamma(name, term):
    b, out, cfg = _physics_batch(), _out([1.5], [0.3]), LossConfig()
    base = compute_loss("force", out, b, cfg).total.item()
    off = compute_loss(name, out, b, cfg, gamma_e=0.0)
    half = compute_loss(name, out, b, cfg, gamma_e=0.5)
    assert off.total.item() == pytest.approx(base)
    assert half.total.item() == pytest.approx(base + 5.0 * 0.5 * half.terms[term].item())
    if term == "joint":
        assert half.terms[term].item() == pytest.approx(abs(5.0 - 0.3 * 1.5 * G))
    else:
        assert half.terms[term].item() == pytest.approx(abs(0.0 - (10.0 - 0.3 * 1.5 * G) / 1.5))


def test_data_loss_is_ten_times_mean_over_properties():
    b, out = _physics_batch(), _out([1.5], [0.3])
    want = 10 * ((math.log1p(1.5) - math.log1p(2.0)) ** 2 + (math.log1p(0.3) - math.log1p(0.25)) ** 2) / 2
    assert compute_loss("data", out, b, LossConfig()).total.item() == pytest.approx(want)
    only_mass = compute_loss("data", out, b, LossConfig(), predicts_mu=False)
    assert only_mass.total.item() == pytest.approx(10 * (math.log1p(1.5) - math.log1p(2.0)) ** 2)


def test_from_label_friction_reproduces_published_code():
    b, out = _physics_batch(), _out([1.5], [0.3])
    parts = compute_loss("force", out, b, LossConfig(friction_force="from_label"))
    # observed friction := mu_true * |F_norm| = 0.25 * 20 = 5 (here equal to the recorded one)
    assert parts.terms["fric"].item() == pytest.approx(abs(0.25 * 20 - 0.3 * 20))
    b2 = b._replace(f_fric_n=torch.zeros_like(b.f_fric_n))  # the recording is ignored
    assert compute_loss("force", out, b2, LossConfig(friction_force="from_label")).terms["fric"].item() == \
        pytest.approx(parts.terms["fric"].item())


def test_fric_mask_can_gate_on_object_velocity():
    b = _physics_batch()._replace(v_obj_mps=torch.zeros(1, T, dtype=torch.float64))
    out = _out([1.5], [0.3])
    assert compute_loss("force", out, b, LossConfig(fric_mask_signal="object")).terms["fric"].item() == 0.0
    assert compute_loss("force", out, b, LossConfig(fric_mask_signal="ee")).terms["fric"].item() > 0.0


def test_single_property_force_uses_only_its_term():
    b, out = _physics_batch(), _out([1.5], [0.3])
    mass_only = compute_loss("force", out, b, LossConfig(), predicts_mu=False)
    assert set(mass_only.terms) == {"net"} and mass_only.total.item() == pytest.approx(10 * 7.5 * 0.5)
    mu_only = compute_loss("force", out, b, LossConfig(), predicts_mass=False)
    assert set(mu_only.terms) == {"fric"} and mu_only.total.item() == pytest.approx(10 * 1.0)


def test_loss_gradients_flow_to_predictions():
    b = _physics_batch()
    m = torch.tensor([1.5], dtype=torch.float64, requires_grad=True)
    mu = torch.tensor([0.3], dtype=torch.float64, requires_grad=True)
    out = EstimatorOutput(m, mu, torch.zeros(1, T), torch.zeros(1, T))
    compute_loss("force_acc", out, b, LossConfig(), gamma_e=1.0).total.backward()
    assert m.grad is not None and mu.grad is not None and m.grad.abs().item() > 0


def test_unknown_loss_name():
    with pytest.raises(KeyError):
        compute_loss("nope", _out([1.0], [0.3]), _physics_batch(), LossConfig())
