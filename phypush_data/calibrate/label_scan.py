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
MASS_FACTOR_RANGE = (0.5, 2.0)  # × the labelled mass, for the simulator's own reading
CHUNK_REQUESTS = 64
MAX_REFINE = 3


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


def _scan(profile, prepared, labels_per_condition, options) -> list[tuple[np.ndarray, list]]:
    """Per condition: (window RMSE, simulated mean trace) for each (mass kg, μ) of its list."""
    w = options.rule.window
    requests = [SimRequest(float(m), float(mu), p.condition.speed_mps)
                for p, labels in zip(prepared, labels_per_condition) for m, mu in labels]
    sims = []
    for i in range(0, len(requests), CHUNK_REQUESTS):  # bounded batches: one MjData per simulated push
        sims += simulate_traces(profile, requests[i:i + CHUNK_REQUESTS], phases=options.phases, rule=options.rule,
                                nthread=options.nthread)
    sims = iter(sims)
    out = []
    for p, labels in zip(prepared, labels_per_condition):
        real = p.real_mean_mps[w]
        errors, means = [], []
        for _ in labels:
            s = next(sims)
            mean = s.traces_mps.mean(axis=0) if len(s.traces_mps) else None
            means.append(mean)
            errors.append(np.inf if mean is None else np.sqrt(np.mean((mean[w] - real) ** 2)))
        out.append((np.array(errors), means))
    return out


def _grid(lo: float, hi: float, step: float) -> np.ndarray:
    return np.round(np.arange(lo, hi + 1e-9, step), 6)


def _around(centre: float, half: float, step: float, bounds: tuple[float, float]) -> np.ndarray:
    g = _grid(centre - half, centre + half, step)
    return g[(g >= bounds[0] - 1e-9) & (g <= bounds[1] + 1e-9)]


def best_mu(profile, prepared: Sequence, options) -> list[BestMu]:
    """One ``BestMu`` per prepared condition (``calibration.PreparedCondition``), at ``options``'
    phases, rule and threads."""
    coarse = _grid(*MU_RANGE, COARSE_STEP)
    first = _scan(profile, prepared, [[(p.condition.mass_kg, mu) for mu in coarse] for p in prepared], options)
    fine = []
    for p, (err, _) in zip(prepared, first):
        grid = _around(coarse[int(np.argmin(err))], COARSE_STEP, FINE_STEP, MU_RANGE)
        fine.append(np.append(grid, p.condition.mu))
    second = _scan(profile, prepared, [[(p.condition.mass_kg, mu) for mu in mus] for p, mus in zip(prepared, fine)],
                   options)
    out = []
    for p, mus, (err, means) in zip(prepared, fine, second):
        k = int(np.argmin(err[:-1]))  # the last entry is the label itself
        trace = () if means[k] is None else tuple(float(x) for x in means[k])
        out.append(BestMu(p.condition.name, p.condition.mu, float(mus[k]), float(err[k]), float(err[-1]), trace))
    return out


@dataclass(frozen=True)
class SimReading:
    """What the simulator reads from a condition's real mean trace: the (m, μ) whose simulated mean
    trace is closest, over MASS_FACTOR_RANGE × the labelled mass and MU_RANGE."""

    condition: str
    mass_label_kg: float
    mu_label: float
    mass_kg: float
    mu: float
    rmse_mps: float
    at_edge: bool = False  # the best point lies on the scanned range's edge: the reading is a bound

    def to_dict(self) -> dict:
        return {"condition": self.condition, "mass_label_kg": self.mass_label_kg, "mu_label": self.mu_label,
                "mass_kg": self.mass_kg, "mass_error_pct": 100.0 * (self.mass_kg / self.mass_label_kg - 1.0),
                "mu": self.mu, "mu_error": self.mu - self.mu_label, "rmse_mm_s": 1e3 * self.rmse_mps,
                "at_edge": self.at_edge}


def simulator_reading(profile, prepared: Sequence, options) -> list[SimReading]:
    """The simulator's own (m, μ) reading of each condition's real mean trace: a coarse grid
    (mass factor and μ in 0.05 steps), then 0.01 steps around its minimum, the fine grid moved while
    its minimum lies a coarse step away. It is the reading a
    perfect simulation-trained estimator would give of the mean trace, so comparing a model's
    zero-shot mean reading with it separates the model's error from what the traces say."""
    factors = _grid(*MASS_FACTOR_RANGE, COARSE_STEP)
    mus = _grid(*MU_RANGE, COARSE_STEP)
    coarse = [(f, mu) for f in factors for mu in mus]
    first = _scan(profile, prepared, [[(p.condition.mass_kg * f, mu) for f, mu in coarse] for p in prepared],
                  options)
    centres = [coarse[int(np.argmin(err))] for err, _ in first]
    # m and μ trade off along a valley, so the coarse minimum can sit a step off: refine, and move the
    # fine grid while its minimum is on its edge (at most MAX_REFINE times)
    for _ in range(MAX_REFINE):
        fine = [[(f, mu) for f in _around(f0, COARSE_STEP, FINE_STEP, MASS_FACTOR_RANGE)
                 for mu in _around(mu0, COARSE_STEP, FINE_STEP, MU_RANGE)] for f0, mu0 in centres]
        second = _scan(profile, prepared, [[(p.condition.mass_kg * f, mu) for f, mu in g]
                                           for p, g in zip(prepared, fine)], options)
        best = [g[int(np.argmin(err))] for g, (err, _) in zip(fine, second)]
        if all(abs(b[0] - c[0]) < COARSE_STEP - 1e-9 and abs(b[1] - c[1]) < COARSE_STEP - 1e-9
               for b, c in zip(best, centres)):
            break
        centres = best
    out = []
    for p, grid, (err, _) in zip(prepared, fine, second):
        k = int(np.argmin(err))
        f, mu = grid[k]
        c = p.condition
        edge = any(abs(v - b) < 1e-9 for v, bounds in ((f, MASS_FACTOR_RANGE), (mu, MU_RANGE)) for b in bounds)
        out.append(SimReading(c.name, c.mass_kg, c.mu, float(c.mass_kg * f), float(mu), float(err[k]), edge))
    return out
