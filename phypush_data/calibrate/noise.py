"""The real arm's velocity noise: a stationary AR(2) process fitted to steady-motion segments.

Real EE velocity carries autocorrelated sensor noise (σ ≈ 2 mm/s, lag-1 ≈ 0.3, facts §5) that the
simulator does not make. The model is fitted by Yule–Walker on the steady part of each whole real
push before contact (past the start-up, up to shortly before the window), each segment detrended
by a straight line so a slow drift does not pass for noise. Pushes logged only as a cut-out
context have too short a steady part and are used only when no whole push exists.

Part of what such a fit calls noise is not noise: ``approach_ripple`` splits the steady approach
of whole pushes, aligned at their start, into the part every push shares (a ripple of the arm
along its path, the same in every push from the same start pose; a simulator without it cannot
match a real mean trace better than it) and what is left of each push.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from phypush_data.errors import InputError

STARTUP_SAMPLES = 150  # the real arm accelerates from rest and settles within 1.5 s
GUARD_SAMPLES = 10  # stop this many samples before the window: the slow-down before contact
MIN_SAMPLES = 30  # fewer steady samples in all than this: no model


@dataclass(frozen=True)
class NoiseModel:
    """x_t = φ1 x_{t−1} + φ2 x_{t−2} + e_t, with σ the std of x (not of the innovation e)."""

    sigma_mps: float
    phi1: float
    phi2: float
    n_samples: int = 0  # samples it was fitted on
    n_segments: int = 0

    @property
    def lag_correlations(self) -> tuple[float, float]:
        rho1 = self.phi1 / (1 - self.phi2)
        return rho1, self.phi1 * rho1 + self.phi2

    @property
    def innovation_sigma_mps(self) -> float:
        rho1, rho2 = self.lag_correlations
        return self.sigma_mps * float(np.sqrt(max(1 - self.phi1 * rho1 - self.phi2 * rho2, 0.0)))

    @classmethod
    def fit(cls, segments) -> NoiseModel:
        """Yule–Walker fit on segments, each detrended by its own straight line."""
        acov = np.zeros(3)
        count, used = 0, 0
        for seg in segments:
            x = np.asarray(seg, dtype=np.float64)
            if len(x) < 5:
                continue
            t = np.arange(len(x))
            x = x - np.polyval(np.polyfit(t, x, 1), t)
            for lag in range(3):
                acov[lag] += np.dot(x[:len(x) - lag], x[lag:])
            count += len(x)
            used += 1
        if count < MIN_SAMPLES or acov[0] <= 0:
            raise InputError(f"too few steady samples ({count}) to fit a noise model; need {MIN_SAMPLES}")
        acov /= count
        rho1, rho2 = acov[1] / acov[0], acov[2] / acov[0]
        phi1 = rho1 * (1 - rho2) / (1 - rho1 ** 2)
        phi2 = (rho2 - rho1 ** 2) / (1 - rho1 ** 2)
        return cls(float(np.sqrt(acov[0])), float(phi1), float(phi2), count, used)

    def sample(self, rng: np.random.Generator, n_draws: int, n_samples: int, burn_in: int = 200) -> np.ndarray:
        """(n_draws, n_samples) stationary noise, m/s."""
        e = rng.normal(0.0, self.innovation_sigma_mps, size=(n_draws, n_samples + burn_in))
        x = np.zeros_like(e)
        for t in range(2, e.shape[1]):
            x[:, t] = self.phi1 * x[:, t - 1] + self.phi2 * x[:, t - 2] + e[:, t]
        return x[:, burn_in:]

    def to_dict(self) -> dict:
        rho1, rho2 = self.lag_correlations
        return {"sigma_mm_s": 1e3 * self.sigma_mps, "phi1": self.phi1, "phi2": self.phi2,
                "lag1": rho1, "lag2": rho2, "innovation_sigma_mm_s": 1e3 * self.innovation_sigma_mps,
                "samples": self.n_samples, "segments": self.n_segments}


def steady_segments(pushes_and_starts, *, whole_only: bool = True) -> list[np.ndarray]:
    """Steady pre-contact segments of ``(RealPush, window start)`` pairs."""
    out = []
    for push, start in pushes_and_starts:
        if whole_only and not push.whole_push:
            continue
        first = STARTUP_SAMPLES if push.whole_push else 0
        seg = push.velocity_mps[first:start - GUARD_SAMPLES]
        if len(seg) >= 5 and np.isfinite(seg).all():
            out.append(seg)
    return out


def fit_noise(pushes_and_starts) -> NoiseModel | None:
    """The noise model of real pushes (whole pushes first; cut-out contexts only when there is none);
    None when even those are too short."""
    pairs = list(pushes_and_starts)
    for whole_only in (True, False):
        try:
            return NoiseModel.fit(steady_segments(pairs, whole_only=whole_only))
        except InputError:
            continue
    return None


MIN_RIPPLE_PUSHES = 4  # fewer whole pushes than this: no split into common ripple and residual


@dataclass(frozen=True)
class ApproachRipple:
    """The steady approach of whole pushes, aligned at their start: common part and residual."""

    common_rms_mps: float  # RMS of the mean over pushes, its own noise (σ²/n) taken out
    residual_sigma_mps: float  # std of each push about that mean (unbiased)
    residual_lag1: float  # lag-1 autocorrelation of the residual
    split_half_correlation: float  # mean of the even pushes against the mean of the odd ones
    n_pushes: int
    n_samples: int  # per push

    def to_dict(self) -> dict:
        return {"common_rms_mm_s": 1e3 * self.common_rms_mps, "residual_sigma_mm_s": 1e3 * self.residual_sigma_mps,
                "residual_lag1": self.residual_lag1, "split_half_correlation": self.split_half_correlation,
                "pushes": self.n_pushes, "samples_per_push": self.n_samples}


def approach_ripple(pushes_and_starts) -> ApproachRipple | None:
    """Split the steady approach (``STARTUP_SAMPLES`` up to ``GUARD_SAMPLES`` before the earliest
    window) of the whole pushes among ``(RealPush, window start)`` pairs; None for fewer than
    ``MIN_RIPPLE_PUSHES`` whole pushes or under ``MIN_SAMPLES`` common samples. Each push is
    detrended by its own straight line, as for the noise fit."""
    pairs = [(p, s) for p, s in pushes_and_starts if p.whole_push]
    if len(pairs) < MIN_RIPPLE_PUSHES:
        return None
    stop = min(s for _, s in pairs) - GUARD_SAMPLES
    if stop - STARTUP_SAMPLES < MIN_SAMPLES:
        return None
    x = np.array([p.velocity_mps[STARTUP_SAMPLES:stop] for p, _ in pairs], dtype=np.float64)
    if not np.isfinite(x).all():
        return None
    t = np.arange(x.shape[1])
    x = x - np.array([np.polyval(np.polyfit(t, row, 1), t) for row in x])
    n = len(x)
    common = x.mean(axis=0)
    residual = (x - common) * np.sqrt(n / (n - 1))
    sigma = float(residual.std())
    common_rms = float(np.sqrt(max(0.0, np.mean(common ** 2) - sigma ** 2 / n)))
    lag1 = float(np.corrcoef(residual[:, 1:].ravel(), residual[:, :-1].ravel())[0, 1])
    halves = float(np.corrcoef(x[0::2].mean(axis=0), x[1::2].mean(axis=0))[0, 1])
    return ApproachRipple(common_rms, sigma, lag1, halves, n, x.shape[1])
