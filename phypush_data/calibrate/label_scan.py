"""Which μ the simulator needs: per condition, at its labelled mass, the μ whose simulated mean trace
is closest to the real one.

A gap at the labels has two possible sources, and this tells them apart. If the trace at the best μ
is close (RMSE near the noise floor), the simulator makes the real trace's shape and only the μ it
maps it to differs from the label. If even the best μ stays far, the shape is wrong. A shared
physical cause moves the best μ the same way for every object on one surface. Best μ values that
differ between objects on the same surface, in either direction, point at the labels or the
conditions instead (a surface worn or placed differently, μ measured once per surface).

The scan is coarse (0.05 steps over ``MU_RANGE``), then fine (0.01 steps within one coarse step
of the coarse minimum), on the same simulation and window rule as the report.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from phypush_data.calibrate.simulation import SimRequest, simulate_traces

MU_RANGE = (0.05, 1.0)
COARSE_STEP, FINE_STEP = 0.05, 0.01


@dataclass(frozen=True)
class BestMu:
    condition: str
    mu_label: float
    mu_best: float
    rmse_best_mps: float  # window RMSE against the real mean trace at mu_best
    rmse_label_mps: float  # at the label, from the same scan's simulation settings
    trace_mps: tuple[float, ...] = ()  # the simulated mean trace at mu_best, cut-trace frame

    def to_dict(self, *, traces: bool = True) -> dict:
        d = {"condition": self.condition, "mu_label": self.mu_label, "mu_best": self.mu_best,
             "mu_best_minus_label": self.mu_best - self.mu_label, "rmse_best_mm_s": 1e3 * self.rmse_best_mps,
             "rmse_label_mm_s": 1e3 * self.rmse_label_mps}
        if traces:
            d["trace_mm_s"] = [round(1e3 * x, 4) for x in self.trace_mps]
        return d


def _scan(profile, prepared, mus_per_condition, options) -> list[tuple[np.ndarray, list]]:
    """Per condition: (window RMSE per μ, simulated mean trace per μ)."""
    w = options.rule.window
    requests = [SimRequest(p.condition.mass_kg, float(mu), p.condition.speed_mps)
                for p, mus in zip(prepared, mus_per_condition) for mu in mus]
    sims = iter(simulate_traces(profile, requests, phases=options.phases, rule=options.rule,
                                nthread=options.nthread))
    out = []
    for p, mus in zip(prepared, mus_per_condition):
        real = p.real_mean_mps[w]
        errors, means = [], []
        for _ in mus:
            s = next(sims)
            mean = s.traces_mps.mean(axis=0) if len(s.traces_mps) else None
            means.append(mean)
            errors.append(np.inf if mean is None else np.sqrt(np.mean((mean[w] - real) ** 2)))
        out.append((np.array(errors), means))
    return out


def best_mu(profile, prepared: Sequence, options) -> list[BestMu]:
    """One ``BestMu`` per prepared condition (``calibration.PreparedCondition``), at ``options``'
    phases, rule and threads."""
    coarse = np.round(np.arange(MU_RANGE[0], MU_RANGE[1] + 1e-9, COARSE_STEP), 6)
    first = _scan(profile, prepared, [coarse] * len(prepared), options)
    fine = []
    for p, (err, _) in zip(prepared, first):
        centre = coarse[int(np.argmin(err))]
        grid = np.round(np.arange(centre - COARSE_STEP, centre + COARSE_STEP + 1e-9, FINE_STEP), 6)
        fine.append(np.append(grid[(grid >= MU_RANGE[0]) & (grid <= MU_RANGE[1])], p.condition.mu))
    second = _scan(profile, prepared, fine, options)
    out = []
    for p, mus, (err, means) in zip(prepared, fine, second):
        k = int(np.argmin(err[:-1]))  # the last entry is the label itself
        trace = () if means[k] is None else tuple(float(x) for x in means[k])
        out.append(BestMu(p.condition.name, p.condition.mu, float(mus[k]), float(err[k]), float(err[-1]), trace))
    return out
