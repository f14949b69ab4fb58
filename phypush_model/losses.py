"""Training losses of PhyPush as pure functions of tensors.

The 60-sample window splits in halves: samples 0..29 are the transient (Newton terms), 30..59
the steady sliding (Coulomb terms). Every physics term is a masked L1 residual averaged over
all active frames of the batch (sum |r| M / max(sum M, 1)).

    L_data        = 10 * mean_p (log(1 + p_hat) - log(1 + p))^2            p in {m, mu}
    L_net         = masked mean |F_net - m_hat a_obj|          M_net:  |a_obj| > 0.3 m/s^2, 1st half
    L_fric        = masked mean |F_fric - mu_hat F_norm|       M_fric: |v| > 0.01 m/s,      2nd half
    L_force       = 10 * (7.5 L_net + 1.0 L_fric)
    L_fric,joint  = masked mean |F_fric - mu_hat m_hat g|                                     (M_fric)
    L_acc         = masked mean |a_obj - (F_push - mu_hat m_hat g) / m_hat|                   (M_fric)
    L_force_joint = L_force + 5 gamma(E) L_fric,joint
    L_force_acc   = L_force + 5 gamma(E) L_acc
    gamma(E)      = 0 for E < start, else min(1, (E - start) / ramp)   (start 300, ramp 600 of 1000)
"""
from __future__ import annotations

from typing import NamedTuple

import torch

from phypush_data.errors import InputError
from phypush_model.batch import WindowBatch
from phypush_model.config import LOSS_NAMES, LossConfig
from phypush_model.model import EstimatorOutput


class LossParts(NamedTuple):
    total: torch.Tensor  # scalar, what backward() gets
    terms: dict[str, torch.Tensor]  # unweighted named terms (scalars), for logging


# ---------------------------------------------------------------- masks and schedule

def net_mask(a_obj_mps2: torch.Tensor, threshold_mps2: float = 0.3) -> torch.Tensor:
    """M_net (N, T): first half of the window where |a_obj| exceeds the threshold."""
    half = a_obj_mps2.shape[1] // 2
    mask = a_obj_mps2.abs() > threshold_mps2
    mask[:, half:] = False
    return mask


def fric_mask(v_mps: torch.Tensor, threshold_mps: float = 0.01) -> torch.Tensor:
    """M_fric (N, T): second half of the window where |v| exceeds the threshold (sliding)."""
    half = v_mps.shape[1] // 2
    mask = v_mps.abs() > threshold_mps
    mask[:, :half] = False
    return mask


def gamma(epoch: int, *, start: int, ramp: int) -> float:
    """Annealing weight of the joint terms at (0-based) ``epoch``."""
    if epoch < start:
        return 0.0
    return min(1.0, (epoch - start) / max(ramp, 1))


def masked_l1(residual: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean |residual| over the active frames of the whole batch; 0 when none is active."""
    m = mask.to(residual.dtype)
    return (residual.abs() * m).sum() / m.sum().clamp_min(1.0)


# ---------------------------------------------------------------- terms

def data_term(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Mean (log1p(pred) - log1p(target))^2 for one property (unscaled)."""
    return (torch.log1p(pred) - torch.log1p(target)).square().mean()


def net_term(mass_kg: torch.Tensor, a_obj_mps2: torch.Tensor, f_net_n: torch.Tensor,
             mask: torch.Tensor) -> torch.Tensor:
    """L_net: Newton's second law residual in N."""
    return masked_l1(f_net_n - mass_kg[:, None] * a_obj_mps2, mask)


def fric_term(mu: torch.Tensor, f_fric_n: torch.Tensor, f_norm_n: torch.Tensor,
              mask: torch.Tensor) -> torch.Tensor:
    """L_fric: Coulomb residual in N with the recorded normal force."""
    return masked_l1(f_fric_n - mu[:, None] * f_norm_n, mask)


def joint_term(mass_kg: torch.Tensor, mu: torch.Tensor, f_fric_n: torch.Tensor,
               mask: torch.Tensor, gravity_mps2: float) -> torch.Tensor:
    """L_fric,joint: Coulomb residual in N with the estimated weight m_hat g as normal force."""
    return masked_l1(f_fric_n - (mu * mass_kg * gravity_mps2)[:, None], mask)


def acc_term(mass_kg: torch.Tensor, mu: torch.Tensor, a_obj_mps2: torch.Tensor,
             f_push_n: torch.Tensor, mask: torch.Tensor, gravity_mps2: float) -> torch.Tensor:
    """L_acc: acceleration residual in m/s^2 of a = (F_push - mu_hat m_hat g) / m_hat."""
    predicted = (f_push_n - (mu * mass_kg * gravity_mps2)[:, None]) / mass_kg[:, None]
    return masked_l1(a_obj_mps2 - predicted, mask)


# ---------------------------------------------------------------- the named losses

def observed_friction(batch: WindowBatch, cfg: LossConfig) -> torch.Tensor:
    """The friction force the Coulomb terms compare against (N, T).

    ``recorded``: the simulator's tangential table force. ``from_label``: mu_true * |F_norm|,
    as the published code synthesised it.
    """
    if cfg.friction_force == "from_label":
        return batch.mu[:, None] * batch.f_norm_n.abs()
    return batch.f_fric_n


def compute_loss(name: str, pred: EstimatorOutput, batch: WindowBatch, cfg: LossConfig, *,
                 gamma_e: float = 0.0, predicts_mass: bool = True,
                 predicts_mu: bool = True) -> LossParts:
    """The named loss (``data``, ``force``, ``force_joint``, ``force_acc``) of one batch.

    ``gamma_e`` is gamma(E) of the current epoch (see ``gamma``); single-property models pass
    ``predicts_mass``/``predicts_mu`` so only their own terms count.
    """
    if name not in LOSS_NAMES:
        raise KeyError(f"unknown loss {name!r}; choose one of {', '.join(LOSS_NAMES)}")
    terms: dict[str, torch.Tensor] = {}
    if name == "data":
        parts = []
        if predicts_mass:
            terms["data_mass"] = data_term(pred.mass_kg, batch.mass_kg)
            parts.append(terms["data_mass"])
        if predicts_mu:
            terms["data_mu"] = data_term(pred.mu, batch.mu)
            parts.append(terms["data_mu"])
        total = cfg.data_scale * torch.stack(parts).mean()
        return LossParts(total, terms)

    if not batch.has_forces:
        raise InputError(f"loss {name!r} needs the recorded object forces (simulated data)")
    if name != "force" and not (predicts_mass and predicts_mu):
        raise InputError(f"loss {name!r} couples m and mu; a single-property model cannot use it")
    f_fric_n = observed_friction(batch, cfg)
    v_gate = batch.velocity_mps if cfg.fric_mask_signal == "ee" else batch.v_obj_mps
    m_fric = fric_mask(v_gate, cfg.fric_mask_mps)
    total = batch.velocity_mps.new_zeros(())
    if predicts_mass:
        terms["net"] = net_term(pred.mass_kg, batch.a_obj_mps2, batch.f_net_n,
                                net_mask(batch.a_obj_mps2, cfg.net_mask_mps2))
        total = total + cfg.force_scale * cfg.lambda_m * terms["net"]
    if predicts_mu:
        terms["fric"] = fric_term(pred.mu, f_fric_n, batch.f_norm_n, m_fric)
        total = total + cfg.force_scale * cfg.lambda_mu * terms["fric"]
    if name == "force_joint":
        terms["joint"] = joint_term(pred.mass_kg, pred.mu, f_fric_n, m_fric, cfg.gravity_mps2)
        total = total + cfg.lambda_joint * gamma_e * terms["joint"]
    elif name == "force_acc":
        terms["acc"] = acc_term(pred.mass_kg, pred.mu, batch.a_obj_mps2, batch.f_push_n, m_fric,
                                cfg.gravity_mps2)
        total = total + cfg.lambda_acc * gamma_e * terms["acc"]
    return LossParts(total, terms)
