"""Sim-to-real calibration figures: the contact dip and its recovery, compared under matched noise.

Two figures summarise how the EE velocity answers the impact (facts §5):
- dip depth: mean velocity over the 30 samples before the model window − the minimum velocity in
  the 30 samples from the window start;
- half-recovery time: on the 3-sample trailing mean, the time from the dip minimum (within those
  30 samples) until the velocity has recovered half of the dip.

The window start is found by the published rule (velocity minimum, then the most negative
backward-difference acceleration within ±20 samples of it, minus 3). Real traces carry autocorrelated
sensor noise that deepens a minimum and shortens an argmin-based time, so a clean simulated trace
is compared only after adding noise with the real traces' own spectrum (an AR(2) process fitted to
their pre-contact part), over many draws, re-finding the window in every noisy copy.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from phypush_data.errors import InputError

SAMPLE_PERIOD_S = 0.01
PRE_SAMPLES = 30  # velocity before contact: mean over this many samples before the window
DIP_SEARCH = 30  # dip minimum: within this many samples from the window start
SMOOTHING = 3  # trailing mean for the recovery time
WINDOW_PRE_CONTACT = 3
ACCEL_RADIUS = 20


@dataclass(frozen=True)
class DipFigures:
    v_before_mps: float
    dip_mps: float
    half_recovery_s: float  # nan when the trace never recovers half of the dip


def window_start(v_mps: np.ndarray, lo: int, hi: int) -> int:
    """Published window rule within [lo, hi): t_v = argmin v, T_min = argmin a within ±20 of t_v."""
    v = np.asarray(v_mps, dtype=np.float64)
    lo, hi = max(1, lo), min(len(v), hi)
    if hi - lo < 2:
        raise InputError(f"empty contact search range [{lo}, {hi})")
    accel = np.diff(v, prepend=v[0]) / SAMPLE_PERIOD_S
    t_v = lo + int(np.argmin(v[lo:hi]))
    a0, a1 = max(lo, t_v - ACCEL_RADIUS), min(hi, t_v + ACCEL_RADIUS + 1)
    return a0 + int(np.argmin(accel[a0:a1])) - WINDOW_PRE_CONTACT


def real_window_start(v_mps: np.ndarray, edge: int = 100) -> int:
    """The rule as the real-robot pipeline applies it: ignore the first and last ``edge`` samples."""
    return window_start(v_mps, edge, len(v_mps) - edge)


def dip_figures(v_mps: np.ndarray, start: int) -> DipFigures:
    """Figures of one trace; the "before" mean uses up to PRE_SAMPLES samples (fewer when the
    trace starts later: a simulated push starts in steady motion 0.375 s before contact)."""
    v = np.asarray(v_mps, dtype=np.float64)
    if start < 10 or start + DIP_SEARCH > len(v):
        raise InputError(f"window start {start} leaves no room for the figures in {len(v)} samples")
    before = float(v[max(0, start - PRE_SAMPLES):start].mean())
    dip = before - float(v[start:start + DIP_SEARCH].min())
    csum = np.cumsum(np.concatenate([[0.0], v]))
    smooth = v.copy()
    smooth[SMOOTHING - 1:] = (csum[SMOOTHING:] - csum[:-SMOOTHING]) / SMOOTHING
    i_min = start + int(np.argmin(smooth[start:start + DIP_SEARCH]))
    target = smooth[i_min] + (before - smooth[i_min]) / 2
    recovered = np.flatnonzero(smooth[i_min:] >= target)
    half = float(recovered[0] * SAMPLE_PERIOD_S) if len(recovered) else float("nan")
    return DipFigures(before, dip, half)


@dataclass(frozen=True)
class NoiseModel:
    """Stationary AR(2) velocity noise x_t = φ1 x_{t−1} + φ2 x_{t−2} + e_t, std σ of x."""

    sigma_mps: float
    phi1: float
    phi2: float

    @property
    def lag_correlations(self) -> tuple[float, float]:
        rho1 = self.phi1 / (1 - self.phi2)
        return rho1, self.phi1 * rho1 + self.phi2

    @classmethod
    def fit(cls, segments: list[np.ndarray]) -> NoiseModel:
        """Yule-Walker fit on detrended segments (each the steady pre-contact part of one trace)."""
        acov = np.zeros(3)
        count = 0
        for seg in segments:
            x = np.asarray(seg, dtype=np.float64)
            t = np.arange(len(x))
            x = x - np.polyval(np.polyfit(t, x, 1), t)
            for lag in range(3):
                acov[lag] += np.dot(x[:len(x) - lag], x[lag:])
            count += len(x)
        if count < 30:
            raise InputError("too few samples to fit a noise model")
        acov /= count
        rho1, rho2 = acov[1] / acov[0], acov[2] / acov[0]
        phi1 = rho1 * (1 - rho2) / (1 - rho1 ** 2)
        phi2 = (rho2 - rho1 ** 2) / (1 - rho1 ** 2)
        return cls(float(np.sqrt(acov[0])), float(phi1), float(phi2))

    def sample(self, rng: np.random.Generator, n_draws: int, n_samples: int, burn_in: int = 200) -> np.ndarray:
        rho1, rho2 = self.lag_correlations
        innovation = self.sigma_mps * np.sqrt(max(1 - self.phi1 * rho1 - self.phi2 * rho2, 0.0))
        e = rng.normal(0.0, innovation, size=(n_draws, n_samples + burn_in))
        x = np.zeros_like(e)
        for t in range(2, e.shape[1]):
            x[:, t] = self.phi1 * x[:, t - 1] + self.phi2 * x[:, t - 2] + e[:, t]
        return x[:, burn_in:]


@dataclass(frozen=True)
class FigureSummary:
    dip_mps: float
    dip_se_mps: float
    half_recovery_s: float
    half_recovery_se_s: float
    v_before_mps: float
    n: int

    def to_dict(self) -> dict:
        return {"dip_mm_s": 1e3 * self.dip_mps, "dip_se_mm_s": 1e3 * self.dip_se_mps,
                "half_recovery_ms": 1e3 * self.half_recovery_s,
                "half_recovery_se_ms": 1e3 * self.half_recovery_se_s,
                "v_before_mm_s": 1e3 * self.v_before_mps, "n": self.n}


def summarise(figures: list[DipFigures]) -> FigureSummary:
    dips = np.array([f.dip_mps for f in figures])
    times = np.array([f.half_recovery_s for f in figures])
    times = times[np.isfinite(times)]
    if len(times) == 0:
        raise InputError("no trace recovered half of its dip")

    def se(x: np.ndarray) -> float:
        return float(x.std(ddof=1) / np.sqrt(len(x))) if len(x) > 1 else float("nan")

    return FigureSummary(float(dips.mean()), se(dips), float(times.mean()), se(times),
                         float(np.mean([f.v_before_mps for f in figures])), len(figures))


def noisy_figures(clean_v_mps: np.ndarray, contact_index: int, noise: NoiseModel, rng: np.random.Generator,
                  n_draws: int, search_before: int = 10, search_after: int = 40) -> list[DipFigures]:
    """Figures of ``n_draws`` noisy copies of one clean simulated trace, each with its own window."""
    v = np.asarray(clean_v_mps, dtype=np.float64)
    draws = v + noise.sample(rng, n_draws, len(v))
    lo, hi = contact_index - search_before, contact_index + search_after
    return [dip_figures(d, window_start(d, lo, hi)) for d in draws]
