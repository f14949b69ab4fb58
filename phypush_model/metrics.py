"""Evaluation metrics: NRMSE with fixed global ranges, bias, physics-law R², per-mass-bin errors.

NRMSE = RMSE / range with the paper's fixed ranges (2.8 kg for mass, 0.55 for mu) in every
domain; "(std)" is the population std of |error| / range; bias = mean(prediction - truth).
Rows whose label or prediction is NaN are left out (single-property models predict NaN).
"""
from __future__ import annotations

import numpy as np

from phypush_model.config import GRAVITY_MPS2, MASS_RANGE_KG, MU_RANGE

_NAN = float("nan")


def _pairs(pred: np.ndarray, true: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    pred, true = np.asarray(pred, dtype=np.float64), np.asarray(true, dtype=np.float64)
    keep = np.isfinite(pred) & np.isfinite(true)
    return pred[keep], true[keep]


def nrmse(pred: np.ndarray, true: np.ndarray, value_range: float) -> float:
    p, t = _pairs(pred, true)
    return float(np.sqrt(np.mean((p - t) ** 2)) / value_range) if p.size else _NAN


def nrmse_std(pred: np.ndarray, true: np.ndarray, value_range: float) -> float:
    p, t = _pairs(pred, true)
    return float(np.std(np.abs(p - t)) / value_range) if p.size else _NAN


def bias(pred: np.ndarray, true: np.ndarray) -> float:
    p, t = _pairs(pred, true)
    return float(np.mean(p - t)) if p.size else _NAN


def scores(pred_mass_kg: np.ndarray, pred_mu: np.ndarray, mass_kg: np.ndarray,
           mu: np.ndarray) -> dict[str, float]:
    """One report cell: nrmse/std/bias for mass and mu, and the row count n."""
    return {"nrmse_mass": nrmse(pred_mass_kg, mass_kg, MASS_RANGE_KG),
            "nrmse_mu": nrmse(pred_mu, mu, MU_RANGE),
            "std_mass": nrmse_std(pred_mass_kg, mass_kg, MASS_RANGE_KG),
            "std_mu": nrmse_std(pred_mu, mu, MU_RANGE),
            "bias_mass": bias(pred_mass_kg, mass_kg),
            "bias_mu": bias(pred_mu, mu),
            "n": int(np.asarray(mass_kg).shape[0])}


def mean_cell(cells: list[dict[str, float]]) -> dict[str, float]:
    """Plain mean of several cells (the D_OOD column); n is the sum."""
    out: dict[str, float] = {}
    for key in cells[0]:
        values = np.array([c[key] for c in cells], dtype=np.float64)
        if key == "n":
            out[key] = int(values.sum())
        else:
            finite = values[np.isfinite(values)]
            out[key] = float(finite.mean()) if finite.size == values.size else _NAN
    return out


def r2(observed: np.ndarray, predicted: np.ndarray) -> float:
    """Coefficient of determination of ``predicted`` as a model of ``observed``."""
    o, p = _pairs(observed, predicted)
    if o.size < 2:
        return _NAN
    ss_tot = float(np.sum((o - o.mean()) ** 2))
    return 1.0 - float(np.sum((o - p) ** 2)) / ss_tot if ss_tot > 0 else _NAN


def physics_r2(pred_mass_kg: np.ndarray, pred_mu: np.ndarray, a_obj_mps2: np.ndarray,
               f_net_n: np.ndarray, f_fric_n: np.ndarray,
               gravity_mps2: float = GRAVITY_MPS2) -> dict[str, float]:
    """Table III: R² of F_net = m_hat a_obj (transient half, window means) and of
    F_fric = mu_hat m_hat g (steady half, window mean of the observed friction)."""
    half = a_obj_mps2.shape[1] // 2
    f_net_obs = f_net_n[:, :half].mean(axis=1)
    f_net_pred = pred_mass_kg * a_obj_mps2[:, :half].mean(axis=1)
    f_fric_obs = f_fric_n[:, half:].mean(axis=1)
    f_fric_pred = pred_mu * pred_mass_kg * gravity_mps2
    return {"newton": r2(f_net_obs, f_net_pred), "coulomb": r2(f_fric_obs, f_fric_pred)}


MASS_BIN_EDGES_KG: tuple[float, ...] = tuple(np.round(np.arange(0.2, 3.0001, 0.2), 6))


def mass_bin_errors(pred_mass_kg: np.ndarray, pred_mu: np.ndarray, mass_kg: np.ndarray,
                    mu: np.ndarray, edges_kg: tuple[float, ...] = MASS_BIN_EDGES_KG
                    ) -> list[dict[str, float]]:
    """RMSE and bias of both properties per true-mass bin (vectorised with bincount)."""
    edges = np.asarray(edges_kg, dtype=np.float64)
    mass_kg = np.asarray(mass_kg, dtype=np.float64)
    index = np.clip(np.searchsorted(edges, mass_kg, side="right") - 1, 0, len(edges) - 2)
    nb = len(edges) - 1
    out_cols = {}
    for key, pred, true in (("mass", pred_mass_kg, mass_kg), ("mu", pred_mu, mu)):
        err = np.asarray(pred, dtype=np.float64) - np.asarray(true, dtype=np.float64)
        ok = np.isfinite(err)
        count = np.bincount(index[ok], minlength=nb)
        sq = np.bincount(index[ok], weights=err[ok] ** 2, minlength=nb)
        lin = np.bincount(index[ok], weights=err[ok], minlength=nb)
        with np.errstate(invalid="ignore", divide="ignore"):
            out_cols[f"rmse_{key}"] = np.where(count > 0, np.sqrt(sq / count), np.nan)
            out_cols[f"bias_{key}"] = np.where(count > 0, lin / count, np.nan)
    n = np.bincount(index, minlength=nb)
    rows = []
    for b in range(nb):
        rows.append({"mass_lo_kg": float(edges[b]), "mass_hi_kg": float(edges[b + 1]), "n": int(n[b]),
                     **{k: float(v[b]) for k, v in out_cols.items()}})
    return rows
