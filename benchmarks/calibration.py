"""Sim-to-real calibration: a robot profile against the real Franka pushes; prints JSON.

    python benchmarks/calibration.py [--real-dir ../shared/real-franka] [--profile P.toml] [--phases 8]
                                     [--fit [--params A,B] [--max-evals 200]] [--read-traces]
                                     [--refit-at-best-mu]

Runs ``phypush_data.calibrate`` (what ``phypush-data calibrate`` runs) on every condition folder of
``<real-dir>/calibration``: per condition the mean-trace RMSE over the model window, the noise
floor, the noise-corrected gap / Δμ-sensitivity ratio and the shape figures, for the shipped
default profile (or ``--profile``), and the μ that fits each condition best at its labelled mass
(``label_scan``: a close fit there means the shape is right and the μ label is what differs).
``--fit`` also fits the profile and reports the leave-one-condition-out scores;
``--read-traces`` gives the simulator's own (m, μ) reading of each real mean trace (what a perfect
simulation-trained estimator would read; compare a model's zero-shot readings with it);
``--refit-at-best-mu`` refits the ``--params`` with each condition at its best μ instead of its label and scores
the refit both ways (how much of the calibrated arm hinges on the μ labels' errors). ``bounds`` checks issue 12's targets on every condition of
0.498 kg or more (RMSE ≤ 1.0 mm/s, ratio ≤ 0.5; the 0.390 kg cube's 5-push mean is too noisy to
hold to them and is reported without a bound).

The real logs are read where they lie (never copied): ``--real-dir`` or $PHYPUSH_REAL_FRANKA,
default ``<repo>/../shared/real-franka``. Exit code 0; 3 when the logs are missing.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import sys
import time
from importlib.metadata import version
from pathlib import Path

import numpy as np

from phypush_data.calibrate import DEFAULT_PARAMS, CalibrationOptions, calibrate
from phypush_data.calibrate.calibration import fit_prepared, prepare, report_dict, score
from phypush_data.calibrate.conditions import load_conditions
from phypush_data.calibrate.label_scan import best_mu
from phypush_data.robot import default_profile, load_profile

REPO = Path(__file__).resolve().parent.parent
DEFAULT_REAL_DIR = REPO.parent / "shared" / "real-franka"
BOUND_MIN_MASS_KG = 0.498
RMSE_BOUND_MM_S = 1.0
RATIO_BOUND = 0.5


def _bounds(conditions: list[dict]) -> dict:
    held = [c for c in conditions if c["mass_kg"] >= BOUND_MIN_MASS_KG - 1e-9]
    rows = [{"condition": c["condition"], "rmse_mm_s": c["rmse_mm_s"], "ratio": c["ratio_gap_over_mu_sensitivity"],
             "rmse_ok": c["rmse_mm_s"] <= RMSE_BOUND_MM_S,
             "ratio_ok": (c["ratio_gap_over_mu_sensitivity"] or np.inf) <= RATIO_BOUND} for c in held]
    return {"rmse_bound_mm_s": RMSE_BOUND_MM_S, "ratio_bound": RATIO_BOUND, "min_mass_kg": BOUND_MIN_MASS_KG,
            "conditions": rows, "all_met": all(r["rmse_ok"] and r["ratio_ok"] for r in rows),
            "unbounded": [c["condition"] for c in conditions if c not in held]}


def refit_at_best_mu(real_dir: Path, profile, options: CalibrationOptions) -> dict:
    """Set each condition's μ to the one its trace fits best, refit the arm, and score the refit at
    those μ and at the labels: how much of the calibrated arm hinges on the μ labels' errors."""
    prepared = prepare(load_conditions([real_dir / "calibration"]), options.rule, [])
    best = best_mu(profile, prepared, options)
    moved = [dataclasses.replace(p, condition=dataclasses.replace(p.condition, mu=b.mu_best))
             for p, b in zip(prepared, best)]
    fit = fit_prepared(profile, moved, dataclasses.replace(options, fit=True))

    def rmse(p, conditions) -> dict:
        return {r.name: 1e3 * r.rmse_mps for r in score(p, conditions, options)}

    return {"best_mu": {b.condition: b.mu_best for b in best}, "values": fit.values(),
            "evaluations": fit.evaluations, "rmse_at_best_mu_mm_s": {"start": rmse(profile, moved),
                                                                   "refit": rmse(fit.profile, moved)},
            "rmse_at_labels_mm_s": {"start": rmse(profile, prepared), "refit": rmse(fit.profile, prepared)}}


def run(real_dir: Path, profile_path: Path | None, options: CalibrationOptions) -> dict:
    profile = load_profile(profile_path) if profile_path else default_profile()
    t0 = time.perf_counter()
    result = calibrate([real_dir / "calibration"], profile, options)
    seconds = time.perf_counter() - t0
    d = report_dict(result, traces=False)
    out = {"benchmark": "calibration", "profile": profile.name, "profile_content_id": profile.content_id(),
           "start": d["start"], "bounds_start": _bounds(d["start"]["conditions"]),
           "noise_model": d["noise_model"], "approach_ripple": d["approach_ripple"], "best_mu": d["best_mu"],
           "simulator_reading": d.get("simulator_reading"), "conditions": d["conditions"], "warnings": d["warnings"],
           "options": d["options"]}
    if "fit" in d:
        out["fit"] = d["fit"]
        out["bounds_fitted"] = _bounds(d["fit"]["conditions"])
        out["fitted_profile"] = d["profile"]
    if "leave_one_out" in d:
        out["leave_one_out"] = d["leave_one_out"]
    out.update({"seconds": seconds, "cpu_count": os.cpu_count(), "threads": options.nthread or os.cpu_count(),
                "versions": {"python": platform.python_version(), "mujoco": version("mujoco"),
                             "numpy": np.__version__, "scipy": version("scipy"), "phypush": version("phypush")}})
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--real-dir", type=Path, default=Path(os.environ.get("PHYPUSH_REAL_FRANKA", DEFAULT_REAL_DIR)))
    parser.add_argument("--profile", type=Path, help="profile to score (default: the shipped one)")
    parser.add_argument("--phases", type=int, default=8)
    parser.add_argument("--fit", action="store_true", help="fit, and report leave-one-condition-out scores")
    parser.add_argument("--params", default=",".join(DEFAULT_PARAMS))
    parser.add_argument("--max-evals", type=int, default=200)
    parser.add_argument("--threads", type=int, default=0)
    parser.add_argument("--read-traces", action="store_true",
                        help="also give the simulator's own (m, μ) reading of each real mean trace (label_scan)")
    parser.add_argument("--refit-at-best-mu", action="store_true",
                        help="also refit --params with each condition at its best μ (refit_at_best_mu)")
    args = parser.parse_args(argv)
    if not (args.real_dir / "calibration").is_dir():
        print(json.dumps({"benchmark": "calibration", "error": f"no real logs at {args.real_dir}"}))
        return 3
    options = CalibrationOptions(phases=args.phases, fit=args.fit, params=tuple(args.params.split(",")),
                                 max_evals=args.max_evals, nthread=args.threads, scan_mu=True,
                                 read_traces=args.read_traces)
    out = run(args.real_dir, args.profile, options)
    profile = load_profile(args.profile) if args.profile else default_profile()
    if args.refit_at_best_mu:
        out["refit_at_best_mu"] = refit_at_best_mu(args.real_dir, profile, options)
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
