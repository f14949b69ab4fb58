"""One calibration: real conditions → traces → simulation at the labels → report, fit, leave-one-out.

``calibrate(paths, profile, options)`` is what ``phypush-data calibrate`` and
``benchmarks/calibration.py`` run. Without ``fit`` it scores ``profile`` and fits only the noise
model; with it, it also searches the chosen parameters on all conditions and, for each
condition, on all the others (leave-one-condition-out), scoring the one left out: a fit that
memorises its conditions shows there as a held-out error well above the fitted one.
"""
from __future__ import annotations

import dataclasses
import json
import os
import secrets
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from phypush_data.calibrate import fit as fitting
from phypush_data.calibrate.conditions import Condition, RealPush, load_conditions
from phypush_data.calibrate.label_scan import BestMu, SimReading, best_mu, simulator_reading
from phypush_data.calibrate.noise import ApproachRipple, NoiseModel, approach_ripple, fit_noise
from phypush_data.calibrate.report import ConditionReport, compare_condition, variant_labels
from phypush_data.calibrate.simulation import SimRequest, check_geometry, simulate_traces
from phypush_data.calibrate.traces import TraceRule, cut_trace
from phypush_data.engine import LOCAL, Engine
from phypush_data.window import WindowError
from phypush_data.errors import InputError
from phypush_data.version import __version__

Progress = Callable[[int, int], None]  # (advance by this many simulator evaluations, planned in all)


@dataclass(frozen=True)
class CalibrationOptions:
    phases: int = 8  # simulated pushes per condition (contact phases of the 10 ms clock)
    rule: TraceRule = field(default_factory=TraceRule)
    fit: bool = False
    params: tuple[str, ...] = fitting.DEFAULT_PARAMS
    method: str = "nelder-mead"
    max_evals: int = 200  # per fit
    leave_one_out: bool = True
    nthread: int = 0  # simulator threads (0: all cores)
    # noisy copies of each simulated push, windows re-found on each (simulation.py); the noise is
    # the model fitted to these real pushes (the profile's own when too few steady samples)
    noise_draws: int = 0
    seed: int = 0
    scan_mu: bool = False  # also find, per condition, the μ that fits best at its mass (label_scan.py)
    read_traces: bool = False  # also the simulator's own (m, μ) reading of each real mean trace
    name: str | None = None  # of the written profile (default: the start's, + "_fitted" after a fit)

    def planned_evaluations(self, n_conditions: int) -> int:
        """Simulator evaluations a progress bar should expect (fits may stop earlier)."""
        scan = (2 if self.scan_mu else 0) + (2 if self.read_traces else 0)  # a coarse and a fine batch each
        if not self.fit:
            return 1 + scan
        loo = n_conditions if self.leave_one_out and n_conditions > 1 else 0
        return 1 + scan + (1 + loo) * (self.max_evals + 1)

    def to_dict(self) -> dict:
        return {"phases": self.phases, "rule": self.rule.to_dict(), "fit": self.fit, "params": list(self.params),
                "method": self.method, "max_evals": self.max_evals, "leave_one_out": self.leave_one_out,
                "noise_draws": self.noise_draws, "seed": self.seed, "scan_mu": self.scan_mu,
                "read_traces": self.read_traces}


@dataclass(frozen=True)
class PreparedCondition:
    condition: Condition
    traces_mps: np.ndarray  # (n, rule.length) real traces
    pushes: tuple[RealPush, ...]  # the n pushes with a valid window
    starts: tuple[int, ...]  # window start of each
    reference_matches: tuple[int, int]  # (pushes whose source window = ours, pushes with a source window)

    @property
    def real_mean_mps(self) -> np.ndarray:
        return self.traces_mps.mean(axis=0)


@dataclass(frozen=True)
class HeldOut:
    condition: str
    fit: fitting.FitResult  # fitted on the other conditions
    report: ConditionReport  # the held-out condition at that fit

    def to_dict(self) -> dict:
        return {"held_out": self.condition, "rmse_mm_s": 1e3 * self.report.rmse_mps,
                "corrected_gap_mm_s": 1e3 * self.report.corrected_gap_mps, "ratio": self.report.ratio,
                "fitted_values": self.fit.values(), "train_cost_mm2": self.fit.cost_mm2,
                "evaluations": self.fit.evaluations}


@dataclass
class CalibrationResult:
    conditions: list[PreparedCondition]
    noise: NoiseModel | None
    start: list[ConditionReport]
    start_profile: object  # the RobotProfile scored and fitted from
    profile: object  # the profile to write: the start (or fitted) one, with the noise model
    fit: fitting.FitResult | None = None
    fitted: list[ConditionReport] | None = None
    held_out: list[HeldOut] | None = None
    warnings: list[str] = field(default_factory=list)
    options: CalibrationOptions = field(default_factory=CalibrationOptions)
    ripple: ApproachRipple | None = None  # the approach's common ripple (noise.approach_ripple)
    best_mu: list[BestMu] | None = None  # options.scan_mu: at the start profile
    readings: list[SimReading] | None = None  # options.read_traces: at the start profile

    def summary(self, reports: Sequence[ConditionReport]) -> dict:
        return {"mean_rmse_mm_s": float(np.mean([1e3 * r.rmse_mps for r in reports])),
                "cost_mm2": float(sum((1e3 * r.rmse_mps) ** 2 for r in reports)),
                "max_ratio": float(max(r.ratio for r in reports))}

    def to_dict(self, *, traces: bool = True) -> dict:
        d = {
            "conditions": [{"name": p.condition.name, **p.condition.labels(), "source": p.condition.source,
                            "pushes": len(p.traces_mps), "window_starts": list(p.starts)} for p in self.conditions],
            "noise_model": self.noise.to_dict() if self.noise else None,
            "approach_ripple": self.ripple.to_dict() if self.ripple else None,
            "start": {"summary": self.summary(self.start),
                      "conditions": [r.to_dict(traces=traces) for r in self.start]},
            "options": self.options.to_dict(), "warnings": self.warnings, "version": __version__,
        }
        if self.best_mu is not None:
            d["best_mu"] = [b.to_dict(traces=traces) for b in self.best_mu]
        if self.readings is not None:
            d["simulator_reading"] = [r.to_dict() for r in self.readings]
        if self.fit is not None:
            d["fit"] = {"method": self.fit.method, "values": self.fit.values(),
                        "scale_factors": {p.text: x for p, x in zip(self.fit.params, self.fit.x) if p.scale},
                        "cost_mm2": self.fit.cost_mm2,
                        "start_cost_mm2": self.fit.start_cost_mm2, "evaluations": self.fit.evaluations,
                        "message": self.fit.message, "summary": self.summary(self.fitted),
                        "conditions": [r.to_dict(traces=traces) for r in self.fitted]}
        if self.held_out is not None:
            d["leave_one_out"] = {"conditions": [h.to_dict() for h in self.held_out],
                                  "mean_rmse_mm_s": float(np.mean([1e3 * h.report.rmse_mps for h in self.held_out]))
                                  if self.held_out else None}
        return d


def prepare(conditions: Sequence[Condition], rule: TraceRule, warnings: list[str]) -> list[PreparedCondition]:
    """Cut every real push by the rule; a push without a valid window is left out with a warning."""
    out = []
    for c in conditions:
        check_geometry(c.name, c.geometry_m)
        traces, kept, starts, matches, refs = [], [], [], 0, 0
        for p in c.pushes:
            try:
                t = cut_trace(p.velocity_mps, rule)
            except WindowError as exc:
                warnings.append(f"{c.name}: push {p.push_id} left out ({exc})")
                continue
            traces.append(t.values_mps)
            kept.append(p)
            starts.append(t.start)
            if p.reference_start is not None:
                refs += 1
                matches += int(p.reference_start == t.start)
        if not traces:
            raise InputError(f"condition {c.name}: no push has a valid window", path=c.source)
        out.append(PreparedCondition(c, np.array(traces), tuple(kept), tuple(starts), (matches, refs)))
    return out


def _requests(prepared: Sequence[PreparedCondition], variants: bool) -> list[SimRequest]:
    out = []
    for p in prepared:
        c = p.condition
        labels = variant_labels(c.mass_kg, c.mu)
        for key in (labels if variants else ["nominal"]):
            out.append(SimRequest(*labels[key], c.speed_mps))
    return out


def _simulate(profile, requests, options: CalibrationOptions, noise: NoiseModel | None):
    return simulate_traces(profile, requests, phases=options.phases, rule=options.rule, nthread=options.nthread,
                           noise=noise, noise_draws=options.noise_draws, seed=options.seed)


def score(profile, prepared: Sequence[PreparedCondition], options: CalibrationOptions,
          noise: NoiseModel | None = None) -> list[ConditionReport]:
    """Full reports (with the μ and mass sensitivities) of ``prepared`` at ``profile``; ``noise``
    for ``options.noise_draws``."""
    sims = _simulate(profile, _requests(prepared, True), options, noise)
    reports = []
    for k, p in enumerate(prepared):
        c = p.condition
        mine = dict(zip(variant_labels(c.mass_kg, c.mu), sims[4 * k: 4 * k + 4]))
        if not len(mine["nominal"].traces_mps):
            raise InputError(f"condition {c.name}: no simulated push gave a valid window at this profile "
                             f"({'; '.join(mine['nominal'].failed[:2])})")
        reports.append(compare_condition(c.name, c.mass_kg, c.mu, p.traces_mps,
                                         {k_: s.traces_mps for k_, s in mine.items() if len(s.traces_mps)},
                                         options.rule, references=p.reference_matches))
    return reports


def _residual_fn(prepared: Sequence[PreparedCondition], options: CalibrationOptions, noise: NoiseModel | None):
    w = options.rule.window
    requests = _requests(prepared, False)

    def residuals(profile) -> list[np.ndarray | None]:
        sims = _simulate(profile, requests, options, noise)
        return [None if not len(s.traces_mps) else s.traces_mps.mean(axis=0)[w] - p.real_mean_mps[w]
                for s, p in zip(sims, prepared)]

    return residuals


def fit_prepared(profile, prepared, options: CalibrationOptions, noise: NoiseModel | None = None,
                 progress: Callable[[int], None] = lambda n: None) -> fitting.FitResult:
    """Fit ``options.params`` of ``profile`` to prepared conditions (their labels as they stand)."""
    params = fitting.parse_parameters(options.params, profile)
    done = [0]

    def on_eval(n: int, _best: float) -> None:
        done[0] = n
        progress(1)

    result = fitting.fit_profile(profile, params, _residual_fn(prepared, options, noise), method=options.method,
                                 max_evals=options.max_evals, on_eval=on_eval)
    if done[0] < options.max_evals + 1:
        progress(options.max_evals + 1 - done[0])  # stopped early: the bar jumps to this fit's end
    return result


@dataclass(frozen=True)
class FitJob:
    """One fit: on every condition (``held_out`` None), or on all but condition ``held_out``."""
    profile: object
    prepared: tuple[PreparedCondition, ...]
    options: CalibrationOptions
    noise: NoiseModel
    held_out: int | None = None


def run_fit_job(job: FitJob, progress: Callable[[int], None] | None = None):
    """The fit and its scores: (FitResult, reports on every condition) or a ``HeldOut``. Both engines
    call this; ``progress(n)`` advances by simulator evaluations."""
    advance = progress or (lambda n: None)
    if job.held_out is None:
        fit = fit_prepared(job.profile, job.prepared, job.options, job.noise, advance)
        return fit, score(fit.profile, job.prepared, job.options, job.noise)
    k = job.held_out
    others = [q for j, q in enumerate(job.prepared) if j != k]
    loo = fit_prepared(job.profile, others, job.options, job.noise, advance)
    return HeldOut(job.prepared[k].condition.name, loo, score(loo.profile, [job.prepared[k]], job.options, job.noise)[0])


def _run_fit_jobs(jobs: list[FitJob], advance: Callable[[int], None], engine: Engine) -> list:
    if not engine.is_ray:
        return [run_fit_job(job, advance) for job in jobs]
    from phypush_data.engine.ray_engine import cluster

    # a task reserves engine.cpus_per_task CPUs and steps the simulator on as many threads
    jobs = [dataclasses.replace(j, options=dataclasses.replace(j.options, nthread=engine.cpus_per_task)) for j in jobs]
    with cluster(engine) as ray_cluster:  # progress per finished fit (a task reports only its end)
        return ray_cluster.run(run_fit_job, jobs, on_done=lambda _: advance(jobs[0].options.max_evals + 1))


def calibrate(paths, profile, options: CalibrationOptions = CalibrationOptions(), *,
              progress: Progress | None = None, engine: Engine = LOCAL) -> CalibrationResult:
    """See the module doc. ``profile``: a ``RobotProfile`` to score and to start a fit from.
    ``engine``: the fits (all conditions, and each leave-one-out fold) run here one after the other,
    or as Ray tasks side by side; the result is the same."""
    warnings: list[str] = []
    conditions = load_conditions(paths, warnings=warnings)
    prepared = prepare(conditions, options.rule, warnings)
    if options.fit:
        fitting.parse_parameters(options.params, profile)  # bad --params: fail before any simulation
    pairs = [(q, s) for p in prepared for q, s in zip(p.pushes, p.starts)]  # (real push, window start)
    noise = fit_noise(pairs)
    if noise is None:
        warnings.append("too few steady real samples to fit a noise model; the profile keeps its own")
    planned = options.planned_evaluations(len(prepared))

    def advance(n: int) -> None:
        if progress is not None:
            progress(n, planned)

    sim_noise = noise or NoiseModel(float(profile.get("noise_sigma_mps")), float(profile.get("noise_ar1")),
                                    float(profile.get("noise_ar2")))
    start = score(profile, prepared, options, sim_noise)
    advance(1)
    result = CalibrationResult(prepared, noise, start, profile, profile, warnings=warnings, options=options,
                               ripple=approach_ripple(pairs))
    if options.scan_mu:
        result.best_mu = best_mu(profile, prepared, options)
        advance(2)
    if options.read_traces:
        result.readings = simulator_reading(profile, prepared, options)
        advance(2)
    if options.fit:
        folds = list(range(len(prepared))) if options.leave_one_out and len(prepared) > 1 else []
        jobs = [FitJob(profile, tuple(prepared), options, sim_noise, held_out) for held_out in [None, *folds]]
        (result.fit, result.fitted), *held_out = _run_fit_jobs(jobs, advance, engine)
        result.held_out = held_out if folds else None
    result.profile = output_profile(result)
    return result


def output_profile(result: CalibrationResult):
    """The profile to write: fitted (or the start) values, the fitted noise model, and what it was
    fitted on."""
    profile = result.fit.profile if result.fit is not None else result.start_profile
    if result.noise is not None:
        profile = profile.replace(noise_sigma_mps=result.noise.sigma_mps, noise_ar1=result.noise.phi1,
                                  noise_ar2=result.noise.phi2)
    reports = result.fitted if result.fitted is not None else result.start
    fitted_on = {
        "tool": f"phypush-data calibrate {__version__}",
        "conditions": [p.condition.name for p in result.conditions],
        "labels": {p.condition.name: {"mass_kg": p.condition.mass_kg, "mu": p.condition.mu,
                                      "speed_mps": p.condition.speed_mps} for p in result.conditions},
        "pushes": {p.condition.name: len(p.traces_mps) for p in result.conditions},
        "parameters": ([p.text for p in result.fit.params] if result.fit is not None else [])
        + (["noise_sigma_mps", "noise_ar1", "noise_ar2"] if result.noise is not None else []),
        "method": result.fit.method if result.fit is not None else "none (noise model only)",
        "phases": result.options.phases,
        "rmse_mm_s": {r.name: 1e3 * r.rmse_mps for r in reports},
        "ratio": {r.name: r.ratio for r in reports},
    }
    if result.held_out:
        fitted_on["leave_one_out_rmse_mm_s"] = {h.condition: 1e3 * h.report.rmse_mps for h in result.held_out}
    name = result.options.name or (f"{profile.name}_fitted" if result.fit is not None else profile.name)
    return dataclasses.replace(profile, name=name, fitted_on=fitted_on,
                               description=f"fitted by phypush-data calibrate on {len(result.conditions)} "
                                           f"condition(s): {', '.join(fitted_on['conditions'])}")


def _json_safe(value):
    """NaN/inf → None, so the report is strict JSON."""
    if isinstance(value, float):
        return value if np.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    return value


def report_dict(result: CalibrationResult, *, traces: bool = True) -> dict:
    """``result.to_dict`` as strict JSON types, with the written profile's values."""
    d = result.to_dict(traces=traces)
    d["profile"] = {"name": result.profile.name, "content_id": result.profile.content_id(),
                    "parameters": {k: (list(v) if isinstance(v, tuple) else v) for k, v in result.profile.values}}
    return _json_safe(d)


def write_report(result: CalibrationResult, folder: str | Path) -> dict[str, Path]:
    """``report.json`` and ``calibration.png`` into ``folder`` (created), each written atomically."""
    from phypush_data.calibrate.figure import draw

    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot create the report folder ({exc.strerror or exc})", path=folder) from None
    target = folder / "report.json"
    tmp = folder / f".report.json.{secrets.token_hex(6)}.tmp"
    try:
        tmp.write_text(json.dumps(report_dict(result), indent=2) + "\n")
        os.replace(tmp, target)
    except OSError as exc:
        raise InputError(f"cannot write the report ({exc.strerror or exc})", path=target) from None
    finally:
        tmp.unlink(missing_ok=True)
    figure = draw(result.start, folder / "calibration.png", rule=result.options.rule, fitted=result.fitted,
                  start_label=f"sim ({result.start_profile.name})", best_mu=result.best_mu)
    return {"report": target, "figure": figure}
