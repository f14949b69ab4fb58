"""Sim-to-real calibration: the default Panda scene against the real Franka pushes; prints JSON.

    python benchmarks/calibration.py [--real-dir ../shared/real-franka] [--phases 8] [--draws 100]

For each real condition (15 cm cube, its mass and inclined-plane μ, 0.08 m/s) the script
simulates the same push with the default scene (``--phases`` pushes whose contact falls at evenly
spaced phases of the 10 ms sampling clock), adds ``--draws`` copies of noise fitted to the real
traces, and compares the contact dip depth and half-recovery time with the real pushes' (all of
them, mean ± standard error). ``within_20pct`` holds when both sim/real ratios are in [0.8, 1.2].

The real logs are read where they lie (never copied): ``--real-dir`` or $PHYPUSH_REAL_FRANKA,
default ``<repo>/../shared/real-franka``. Exit code 0; 3 when the logs are missing.
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import sys
import time
from importlib.metadata import version
from pathlib import Path

import numpy as np

from phypush_data.sim import calibration as cal
from phypush_data.sim.push import SAMPLE_PERIOD_S, PushConfig, PushParams, simulate_pushes

REPO = Path(__file__).resolve().parent.parent
DEFAULT_REAL_DIR = REPO.parent / "shared" / "real-franka"


def _key_values(path: Path) -> dict[str, str]:
    with open(path, newline="") as f:
        return {row[0].strip(): row[1].strip() for row in csv.reader(f) if len(row) >= 2}


def _velocity(path: Path) -> np.ndarray:
    with open(path, newline="") as f:
        return np.array([float(row["v_y"]) for row in csv.DictReader(f)])


def load_conditions(real_dir: Path) -> list[dict]:
    conditions = []
    for folder in sorted((real_dir / "calibration").iterdir()):
        truth = folder / "ground_truth.csv"
        if not truth.is_file():
            continue
        gt = _key_values(truth)
        traces, starts = [], []
        for full in sorted(folder.glob("iter*_full.csv"), key=lambda p: int(p.name[4:].split("_")[0])):
            traces.append(_velocity(full))
            meta = _key_values(full.with_name(full.name.replace("_full.csv", "_metadata.csv")))
            starts.append(int(meta["INF_START_ABS"]))
        conditions.append({"name": folder.name, "mass_kg": float(gt["M_GT"]), "mu": float(gt["MU_GT"]),
                           "traces": traces, "logged_window_starts": starts})
    return conditions


def run(real_dir: Path, phases: int, draws: int, seed: int) -> dict:
    conditions = load_conditions(real_dir)
    segments = []
    for c in conditions:
        c["starts"] = [cal.real_window_start(v) for v in c["traces"]]
        c["real"] = cal.summarise([cal.dip_figures(v, s) for v, s in zip(c["traces"], c["starts"])])
        # steady motion before contact (past the start-up overshoot) for the noise fit
        segments += [v[150:s - 10] for v, s in zip(c["traces"], c["starts"])]
    noise = cal.NoiseModel.fit(segments)

    config = PushConfig()  # the default Panda scene, as the dataset uses it
    step_m = config.speed_mps * SAMPLE_PERIOD_S
    params = [PushParams(push_id=i * phases + p, mass_kg=c["mass_kg"], mu=c["mu"], cube_offset_m=step_m * p / phases)
              for i, c in enumerate(conditions) for p in range(phases)]
    t0 = time.perf_counter()
    pushes = simulate_pushes(config, params, seed=None, nthread=0)
    sim_s = time.perf_counter() - t0
    rng = np.random.default_rng(seed)
    report = []
    for i, c in enumerate(conditions):
        mine = pushes[i * phases:(i + 1) * phases]
        failed = [p.failure_reason for p in mine if not p.ok]
        noisy, clean = [], []
        for p in mine:
            v = p.ee.linear_velocity_mps[:, 1]
            clean.append(cal.dip_figures(v, cal.window_start(v, p.contact_index - 10, p.contact_index + 40)))
            noisy += cal.noisy_figures(v, p.contact_index, noise, rng, draws)
        sim = cal.summarise(noisy)
        real = c["real"]
        ratio = {"dip": sim.dip_mps / real.dip_mps, "half_recovery": sim.half_recovery_s / real.half_recovery_s}
        report.append({
            "condition": c["name"], "mass_kg": c["mass_kg"], "mu": c["mu"],
            "real": real.to_dict(), "sim": sim.to_dict(), "sim_clean": cal.summarise(clean).to_dict(),
            "ratio_sim_over_real": ratio,
            # how far the real mean itself is uncertain, relative: the ratio's own error bar
            "ratio_se_from_real": {"dip": ratio["dip"] * real.dip_se_mps / real.dip_mps,
                                   "half_recovery": ratio["half_recovery"] * real.half_recovery_se_s / real.half_recovery_s},
            "within_20pct": bool(all(0.8 <= r <= 1.2 for r in ratio.values())),
            "real_window_rule_matches_log": sum(a == b for a, b in zip(c["starts"], c["logged_window_starts"])),
            "n_real": len(c["traces"]), "sim_failed": failed,
        })
    rho1, rho2 = noise.lag_correlations
    return {
        "benchmark": "calibration", "conditions": report,
        "all_within_20pct": all(r["within_20pct"] for r in report),
        "noise_model": {"sigma_mm_s": 1e3 * noise.sigma_mps, "lag1": rho1, "lag2": rho2,
                        "phi1": noise.phi1, "phi2": noise.phi2},
        "method": {"phases": phases, "draws_per_phase": draws, "seed": seed,
                   "pre_samples": cal.PRE_SAMPLES, "dip_search_samples": cal.DIP_SEARCH,
                   "smoothing_samples": cal.SMOOTHING},
        "sim_config": config.to_dict(), "sim_seconds": sim_s,
        "versions": {"python": platform.python_version(), "mujoco": version("mujoco"), "numpy": np.__version__},
        "cpu_count": os.cpu_count(),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--real-dir", type=Path, default=Path(os.environ.get("PHYPUSH_REAL_FRANKA", DEFAULT_REAL_DIR)))
    parser.add_argument("--phases", type=int, default=8)
    parser.add_argument("--draws", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    if not (args.real_dir / "calibration").is_dir():
        print(json.dumps({"benchmark": "calibration", "error": f"no real logs at {args.real_dir}"}))
        return 3
    print(json.dumps(run(args.real_dir, args.phases, args.draws, args.seed), indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
