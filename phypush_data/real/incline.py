"""Ground-truth friction from an inclined plane: μ = tan θ − 2d / (g t² cos θ) per timed slide.

An object released from rest slides a distance ``d`` down a ramp at angle ``θ`` in time ``t``:
d = ½ a t² with a = g (sin θ − μ cos θ), hence the formula. A trial faster than a frictionless
slide implies μ < 0 and is rejected, as are non-positive times and distances and angles outside
(0°, 90°).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from phypush_data.errors import InputError
from phypush_data.records import InclineMeasurement, Labels, MassSource, MuSource

GRAVITY_MPS2 = 9.81  # as used across the pipeline; override with g_mps2=


@dataclass(frozen=True)
class InclineResult:
    measurement: InclineMeasurement
    mu_trials: tuple[float, ...]
    mu_mean: float
    # sample std (ddof = 1) and standard error of the mean; None for a single trial, where the
    # spread is undefined (reporting 0 would claim a perfectly repeatable measurement)
    mu_std: float | None
    mu_sem: float | None
    g_mps2: float

    def to_dict(self) -> dict:
        m = self.measurement
        return {"theta_deg": m.theta_deg, "distance_m": m.distance_m, "times_s": list(m.times_s),
                "g_mps2": self.g_mps2, "mu_trials": list(self.mu_trials), "mu_mean": self.mu_mean,
                "mu_std": self.mu_std, "mu_std_ddof": 1, "mu_sem": self.mu_sem, "n_trials": len(self.mu_trials),
                "formula": "mu = tan(theta) - 2 d / (g t^2 cos(theta))"}


def incline_mu(theta_deg: float, distance_m: float, times_s: Sequence[float], *,
               g_mps2: float = GRAVITY_MPS2) -> np.ndarray:
    """μ of each trial; raises InputError for impossible inputs or trials implying μ < 0."""
    theta = float(theta_deg)
    d = float(distance_m)
    t = np.asarray(list(times_s), dtype=np.float64)
    if not math.isfinite(theta) or not 0.0 < theta < 90.0:
        raise InputError(f"incline angle θ = {theta_deg}° must be strictly between 0° and 90°")
    if not math.isfinite(d) or d <= 0:
        raise InputError(f"sliding distance d = {distance_m} m must be > 0")
    if not math.isfinite(g_mps2) or g_mps2 <= 0:
        raise InputError(f"gravity g = {g_mps2} m/s² must be > 0")
    if t.size == 0:
        raise InputError("give at least one slide time")
    for i, ti in enumerate(t, 1):
        if not math.isfinite(ti) or ti <= 0:
            raise InputError(f"trial {i}: slide time t = {ti} s must be > 0")
    rad = math.radians(theta)
    mu = math.tan(rad) - 2.0 * d / (g_mps2 * t**2 * math.cos(rad))
    t_min = math.sqrt(2.0 * d / (g_mps2 * math.sin(rad)))
    for i, (ti, mi) in enumerate(zip(t, mu), 1):
        if mi < 0:
            raise InputError(f"trial {i}: t = {ti} s implies μ = {mi:.4f} < 0 (a frictionless slide of "
                             f"{d} m at {theta}° takes {t_min:.3f} s); check the time, distance and angle")
    return mu


def mu_from_incline(measurement: InclineMeasurement, *, g_mps2: float = GRAVITY_MPS2) -> InclineResult:
    mu = incline_mu(measurement.theta_deg, measurement.distance_m, measurement.times_s, g_mps2=g_mps2)
    n = len(mu)
    std = float(mu.std(ddof=1)) if n > 1 else None
    return InclineResult(measurement=measurement, mu_trials=tuple(float(x) for x in mu), mu_mean=float(mu.mean()),
                         mu_std=std, mu_sem=std / math.sqrt(n) if std is not None else None, g_mps2=g_mps2)


def measure(theta_deg: float, distance_m: float, times_s: Sequence[float], *,
            g_mps2: float = GRAVITY_MPS2) -> InclineResult:
    return mu_from_incline(InclineMeasurement(float(theta_deg), float(distance_m), tuple(float(t) for t in times_s)),
                           g_mps2=g_mps2)


def incline_labels(measurement: InclineMeasurement, *, mass_kg: float | None = None,
                   g_mps2: float = GRAVITY_MPS2) -> Labels:
    """Labels for a real recording: μ from the incline (provenance kept), mass weighed if given."""
    result = mu_from_incline(measurement, g_mps2=g_mps2)
    return Labels(mass_kg=mass_kg, mass_source=MassSource.SCALE if mass_kg is not None else MassSource.UNKNOWN,
                  mu=result.mu_mean, mu_source=MuSource.INCLINE, incline=measurement)
