"""Per-condition metrics: how far the simulated mean trace is from the real one, against how much
μ and mass move it, and the shape figures that say where they differ.

Everything is computed on traces cut by ``traces.TraceRule`` (lead + model window); the RMSE and
the sensitivities only over the model window.

- RMSE: real mean trace against the simulated mean trace at exactly the labels.
- σ: the real traces' per-sample std around their mean, pooled over the window (√ of the mean
  variance). σ/√n is the noise left in an n-push mean, so the noise-corrected gap is
  √max(0, RMSE² − σ²/n).
- Sensitivity: RMS change of the simulated mean trace for μ − 0.1, μ + 0.1 and m × 1.2; the ratio
  is the corrected gap over the smaller μ change. Below 1, the simulator is closer to the robot
  than a 0.1 change of μ is to the unchanged simulation.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from phypush_data.calibrate.traces import TraceRule, mean_and_std

PRE_GUARD_SAMPLES = 5  # the pre-contact speed stops this many samples before the window (the slow-down)
DIP_SEARCH_SAMPLES = 30  # the dip minimum lies within this many samples from the window start
PLATEAU_FRACTION = 0.25  # the plateau: speed within this fraction of the dip above its minimum
END_SAMPLES = 10  # the speed at the end of the window: mean over its last samples
DELTA_MU = 0.1
MASS_FACTOR = 1.2
MIN_VARIANT_MU = 0.01  # μ − 0.1 is floored here for slippery conditions


@dataclass(frozen=True)
class TraceFeatures:
    pre_contact_mps: float  # mean speed before contact (past the slow-down)
    slowdown_mps: float  # pre-contact speed − speed one sample before T_min
    dip_mps: float  # pre-contact speed − minimum after contact
    dip_time_s: float  # T_min → minimum
    plateau_s: float  # time the speed stays within PLATEAU_FRACTION of the dip above its minimum
    half_recovery_s: float  # minimum → half of the dip recovered (nan: never)
    recovery_75_s: float  # minimum → 75 % recovered (nan: never)
    overshoot_mps: float  # highest speed after the minimum − pre-contact speed (≤ 0: none)
    overshoot_time_s: float  # T_min → that peak
    end_mps: float  # mean speed over the window's last END_SAMPLES samples

    def to_dict(self) -> dict:
        out = {}
        for key, value in asdict(self).items():
            unit = "_mps" if key.endswith("_mps") else "_s"
            scale, suffix = (1e3, "_mm_s") if unit == "_mps" else (1e3, "_ms")
            out[key[: -len(unit)] + suffix] = None if not math.isfinite(value) else scale * value
        return out


def trace_features(trace_mps: np.ndarray, rule: TraceRule = TraceRule()) -> TraceFeatures:
    """The shape figures of one cut trace (or of a mean trace)."""
    v = np.asarray(trace_mps, dtype=np.float64)
    dt, c, lead = rule.dt_s, rule.contact_offset, rule.lead_samples
    pre = float(v[: max(1, lead - PRE_GUARD_SAMPLES)].mean())
    i_min = lead + int(np.argmin(v[lead: lead + DIP_SEARCH_SAMPLES]))
    v_min = float(v[i_min])
    dip = pre - v_min
    near = v <= v_min + PLATEAU_FRACTION * max(dip, 0.0)
    lo = i_min
    while lo > lead and near[lo - 1]:
        lo -= 1
    hi = i_min
    while hi + 1 < len(v) and near[hi + 1]:
        hi += 1

    def recovered(fraction: float) -> float:
        after = np.flatnonzero(v[i_min:] >= v_min + fraction * dip)
        return float(after[0] * dt) if len(after) and dip > 0 else float("nan")

    i_peak = i_min + int(np.argmax(v[i_min:]))
    return TraceFeatures(
        pre_contact_mps=pre, slowdown_mps=pre - float(v[c - 1]), dip_mps=dip, dip_time_s=(i_min - c) * dt,
        plateau_s=(hi - lo + 1) * dt, half_recovery_s=recovered(0.5), recovery_75_s=recovered(0.75),
        overshoot_mps=float(v[i_peak]) - pre, overshoot_time_s=(i_peak - c) * dt,
        end_mps=float(v[-END_SAMPLES:].mean()))


def rms_mps(a: np.ndarray, b: np.ndarray) -> float:
    d = np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64)
    return float(np.sqrt(np.mean(d ** 2)))


def corrected_gap_mps(rmse_mps: float, sigma_mps: float, n: int) -> float:
    """√max(0, RMSE² − σ²/n): the gap with the noise of an n-push mean taken out."""
    return float(np.sqrt(max(0.0, rmse_mps ** 2 - sigma_mps ** 2 / max(n, 1))))


def variant_labels(mass_kg: float, mu: float) -> dict[str, tuple[float, float]]:
    """(mass, μ) of the nominal simulation and of the three sensitivity variants."""
    return {"nominal": (mass_kg, mu), "mu_minus": (mass_kg, max(MIN_VARIANT_MU, mu - DELTA_MU)),
            "mu_plus": (mass_kg, mu + DELTA_MU), "mass_plus": (mass_kg * MASS_FACTOR, mu)}


@dataclass(frozen=True)
class ConditionReport:
    name: str
    mass_kg: float
    mu: float
    n_real: int
    n_sim: int
    rmse_mps: float
    sigma_mps: float
    corrected_gap_mps: float
    sensitivity_mps: dict[str, float]  # mu_minus / mu_plus / mass_plus → RMS trace change
    ratio: float  # corrected gap / smaller μ sensitivity
    real: TraceFeatures
    sim: TraceFeatures
    traces_mps: dict[str, list[float]]  # real_mean, real_std, sim and the variants, cut-trace frame
    window_rule_matches_reference: int | None = None  # pushes whose source window equals ours
    n_reference: int = 0
    # real − sim RMS over the lead, before contact: the arm alone in steady motion, no object
    lead_rmse_mps: float = float("nan")

    @property
    def noise_floor_mps(self) -> float:
        return self.sigma_mps / math.sqrt(max(self.n_real, 1))

    def to_dict(self, *, traces: bool = True) -> dict:
        d = {"condition": self.name, "mass_kg": self.mass_kg, "mu": self.mu, "n_real": self.n_real,
             "n_sim": self.n_sim, "rmse_mm_s": 1e3 * self.rmse_mps, "sigma_mm_s": 1e3 * self.sigma_mps,
             "noise_floor_mm_s": 1e3 * self.noise_floor_mps, "corrected_gap_mm_s": 1e3 * self.corrected_gap_mps,
             "sensitivity_mm_s": {k: 1e3 * v for k, v in self.sensitivity_mps.items()},
             "ratio_gap_over_mu_sensitivity": self.ratio,
             "features_real": self.real.to_dict(), "features_sim": self.sim.to_dict(),
             "window_rule_matches_reference": self.window_rule_matches_reference, "n_reference": self.n_reference,
             "lead_rmse_mm_s": 1e3 * self.lead_rmse_mps}
        if traces:
            d["traces_mm_s"] = {k: [round(1e3 * x, 4) for x in v] for k, v in self.traces_mps.items()}
        return d


def compare_condition(name: str, mass_kg: float, mu: float, real_traces: np.ndarray,
                      sim_traces: dict[str, np.ndarray], rule: TraceRule = TraceRule(), *,
                      references: tuple[int, int] | None = None) -> ConditionReport:
    """Metrics of one condition. ``real_traces``: (n, rule.length); ``sim_traces``: variant name
    (``variant_labels``' keys) → (k, rule.length) simulated traces of that variant;
    ``references``: (pushes whose source window equals ours, pushes with a source window)."""
    w = rule.window
    real_mean, real_std = mean_and_std(real_traces)
    sims = {k: mean_and_std(v)[0] for k, v in sim_traces.items()}
    sim = sims["nominal"]
    n = len(real_traces)
    rmse = rms_mps(real_mean[w], sim[w])
    sigma = float(np.sqrt(np.mean(real_std[w] ** 2)))
    gap = corrected_gap_mps(rmse, sigma, n)
    sens = {k: rms_mps(sims[k][w], sim[w]) for k in ("mu_minus", "mu_plus", "mass_plus") if k in sims}
    mu_sens = min((sens[k] for k in ("mu_minus", "mu_plus") if k in sens), default=float("nan"))
    ratio = gap / mu_sens if mu_sens > 0 else float("nan")
    traces = {"real_mean": real_mean.tolist(), "real_std": real_std.tolist(),
              **{("sim" if k == "nominal" else f"sim_{k}"): v.tolist() for k, v in sims.items()}}
    matches, n_ref = references if references is not None else (None, 0)
    return ConditionReport(name, mass_kg, mu, n, len(sim_traces["nominal"]), rmse, sigma, gap, sens, ratio,
                           trace_features(real_mean, rule), trace_features(sim, rule), traces, matches, n_ref,
                           rms_mps(real_mean[:w.start], sim[:w.start]) if w.start else float("nan"))
