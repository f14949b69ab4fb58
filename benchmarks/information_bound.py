"""How well can any estimator read (m, μ) from one noisy, randomized push? A Cramér–Rao bound.

For a grid of (m, μ) over the seen domain, the simulator's noise-free trace is differentiated (central
differences at ± half a prior std) with respect to m, μ and every nuisance the default randomization
draws: each joint's armature, damping, dry friction and gains, command latency, speed error, pad
compliance, cube size, and the contact's phase of the 100 Hz clock. With the profile's AR(2) sensor
noise as the covariance Σ (σ scaled by E[s²] of the drawn noise scale s), the Bayesian Fisher
information is Jᵀ Σ⁻¹ J plus the nuisances' prior precisions; its inverse bounds the error variance of
any unbiased estimator of m and μ given this input. The bound is optimistic: the window is cut at the
noise-free contact (on a real push the noise moves it) and the model is linear over each prior range.

    python benchmarks/information_bound.py                 # 12 grid points, about 1-2 min on 2 cores
    python benchmarks/information_bound.py --grid 5 4 --pre-contact 3 30 --json-out bound.json
    python benchmarks/information_bound.py --cells seen ood_m ood_mu ood_m_mu   # Table I's cells, ~10 min
    python benchmarks/information_bound.py --cells --at 0.498 0.433 --at 1.456 0.342   # one push, per condition

Prints JSON: the NRMSE bound (global ranges 2.8 kg / 0.55, as Table I) averaged over the grid for
noise only, noise + nuisances, and per nuisance group (which ones cost the most), for each pre-contact
length asked for (3 is the model window; more shows what the approach segment would add).
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
from dataclasses import dataclass

import numpy as np
from scipy.linalg import toeplitz

from phypush_data.errors import PhyPushError
from phypush_data.robot.profile import default_profile
from phypush_data.robot.randomization import Draw, load_randomization
from phypush_data.sim.push import SAMPLE_PERIOD_S, PushConfig, PushParams, simulate_pushes
from phypush_data.window import DEFAULT_WINDOW_LENGTH, find_contact_index

MASS_RANGE_KG, MU_RANGE = 2.8, 0.55  # Table I's normalisation (the global label ranges)
SEEN_MASS_KG, SEEN_MU = (0.2, 2.0), (0.15, 0.5)
PHASES = 3  # contact phases of the sampling clock averaged per grid point
STEP_STD = 0.5  # finite-difference step, in prior standard deviations


@dataclass(frozen=True)
class Nuisance:
    name: str  # parameter name, "name[i]", "cube_edge_m" or "phase"
    group: str
    base: float
    std: float  # prior std (a uniform range's width / √12)


def nuisances(randomization, profile, edge_m: float, step_m: float) -> list[Nuisance]:
    out = []
    for spec in randomization.ranges:
        if spec.name == "noise_sigma_mps":
            continue  # the noise level enters through Σ
        names = [spec.name]
        base_all = [edge_m] if spec.name == "cube_edge_m" else np.atleast_1d(profile.get(spec.name))
        if spec.name != "cube_edge_m" and np.ndim(profile.get(spec.name)) == 1:
            names = [f"{spec.name}[{i}]" for i in range(len(base_all))]
        for k, (name, base) in enumerate(zip(names, base_all)):
            base, lo, hi = float(base), spec.lo[min(k, len(spec.lo) - 1)], spec.hi[min(k, len(spec.hi) - 1)]
            if base == 0.0 and spec.kind == "scale":
                continue  # a zero scaled by anything stays zero
            if spec.kind == "scale":
                a, b = base * lo, base * hi
            else:
                a, b = lo, hi
            out.append(Nuisance(name, spec.name, (a + b) / 2, (b - a) / np.sqrt(12.0)))
    out.append(Nuisance("phase", "contact_phase", step_m / 2, step_m / np.sqrt(12.0)))
    return out


def ar2_covariance(sigma: float, phi1: float, phi2: float, n: int) -> np.ndarray:
    """(n, n) covariance of a stationary AR(2) process of marginal std ``sigma`` (Yule–Walker recursion)."""
    rho = np.empty(n)
    rho[0] = 1.0
    if n > 1:
        rho[1] = phi1 / (1 - phi2)
    for k in range(2, n):
        rho[k] = phi1 * rho[k - 1] + phi2 * rho[k - 2]
    return sigma ** 2 * toeplitz(rho)


# The window is cut at the contact, so what only moves the contact in time is not a nuisance beyond
# the clock phase: a bigger cube moves away by half its growth and a faster arm starts farther, so
# both touch at the nominal time. Distance from the start to the contact at the nominal speed:
APPROACH_M = 0.08 * 0.9805 * 0.375


def _params(profile, nuis: list[Nuisance], values: dict[str, float], mass: float, mu: float, pid: int):
    prof, edge, offset = profile, None, 0.0
    vec: dict[str, np.ndarray] = {}
    for n in nuis:
        v = values.get(n.name, n.base)
        if n.name == "phase":
            offset += v
        elif n.name == "cube_edge_m":
            edge = v
            offset += (v - n.base) / 2
        elif n.name == "speed_scale":
            prof = prof.replace(speed_scale=v)
            offset += APPROACH_M * (v / n.base - 1)
        elif "[" in n.name:
            key, i = n.name[:-1].split("[")
            vec.setdefault(key, np.array(profile.get(key), dtype=float))[int(i)] = v
        else:
            prof = prof.replace(**{n.name: v})
    if vec:
        prof = prof.replace(**vec)
    # ``values`` names what was drawn: only those fields become per-simulation in the batch
    drawn = tuple((g, 0.0, "") for g in sorted({n.group for n in nuis}) if g != "contact_phase")
    draw = Draw(profile=prof, cube_edge_m=edge if edge is not None else 0.15, noise_entropy=None, values=drawn)
    return PushParams(push_id=pid, mass_kg=mass, mu=mu, cube_offset_m=offset, randomized=draw)


def jacobians(profile, nuis, mass, mu, pre_contact_max: int, length_max: int, nthread: int,
              speed_mps: float = 0.08):
    """J (T, 2 + k) of the raw velocity over [contact − pre_contact_max, contact − 3 + length_max)."""
    h_m, h_mu = 0.02 * mass, 0.02
    columns = [("mass", h_m), ("mu", h_mu)] + [(n.name, STEP_STD * n.std) for n in nuis]
    params = [_params(profile, nuis, {}, mass, mu, 0)]
    for name, h in columns:
        for sign in (+1, -1):
            vals = {}
            m, u = mass, mu
            if name == "mass":
                m = mass + sign * h
            elif name == "mu":
                u = mu + sign * h
            else:
                vals[name] = next(n.base for n in nuis if n.name == name) + sign * h
            params.append(_params(profile, nuis, vals, m, u, len(params)))
    duration_s = None if length_max <= DEFAULT_WINDOW_LENGTH else \
        APPROACH_M / speed_mps + 0.2 + length_max * SAMPLE_PERIOD_S
    config = PushConfig(profile=profile, speed_mps=speed_mps, mass_range_kg=(0.1, 3.2), mu_range=(0.1, 0.8),
                        phase_jitter=False, duration_s=duration_s)
    pushes = simulate_pushes(config, params, nthread=nthread)
    if not all(p.ok for p in pushes):
        return None
    direction = np.asarray(pushes[0].header.direction, dtype=float)
    v = np.stack([p.ee.linear_velocity_mps @ direction for p in pushes])
    contact = find_contact_index(v[0], hint_index=pushes[0].contact_index)
    lo, hi = contact - pre_contact_max, contact - 3 + length_max
    v = v[:, lo:hi]
    cols = [(v[1 + 2 * k] - v[2 + 2 * k]) / (2 * h) for k, (_, h) in enumerate(columns)]
    return np.stack(cols, axis=1)


def crb(J: np.ndarray, sigma_inv: np.ndarray, prior_std: np.ndarray, keep: np.ndarray,
        label_prior_std: np.ndarray | None = None) -> np.ndarray:
    """CRB (2, 2) for (m, μ), the nuisance columns in ``keep`` marginalised under their priors (the
    others known exactly). ``label_prior_std``: also a Gaussian prior on (m, μ) of the seen domain's
    spread, which is what a model trained on that domain can lean on (so it is no longer a bound for
    an unbiased estimator, but the error a linear-Gaussian Bayes estimator would reach)."""
    Jk = np.concatenate([J[:, :2], J[:, 2:][:, keep]], axis=1)
    fisher = Jk.T @ sigma_inv @ Jk
    fisher[2:, 2:] += np.diag(1.0 / prior_std[keep] ** 2)
    if label_prior_std is not None:
        fisher[:2, :2] += np.diag(1.0 / label_prior_std ** 2)
    return np.linalg.inv(fisher)[:2, :2]


# Table I's domains: (mass range kg, μ range) of each cell; the OOD cells have no label prior (what
# lies out of the training range is exactly what a model cannot have learned).
CELLS = {"seen": ((0.2, 2.0), (0.15, 0.5)), "ood_m": ((2.0, 3.0), (0.15, 0.5)),
         "ood_mu": ((0.2, 2.0), (0.5, 0.7)), "ood_m_mu": ((2.0, 3.0), (0.5, 0.7))}


@dataclass
class Setup:
    profile: object
    nuisances: list
    groups: list
    sigma_mps: float
    pre_contact: list
    lengths: list
    threads: int
    speed_mps: float = 0.08


def point_variances(setup: Setup, mass: float, mu: float, label_prior: np.ndarray | None = None):
    """{(window, case): the (m, μ) error covariance (2, 2)} at one (m, μ), averaged over the clock phases;
    None if a push failed."""
    nuis, prof = setup.nuisances, setup.profile
    prior = np.array([n.std for n in nuis])
    cases = {"noise_only": np.zeros(len(nuis), bool), "noise_and_all_nuisances": np.ones(len(nuis), bool)}
    cases.update({f"noise_and_{g}": np.array([n.group == g for n in nuis]) for g in setup.groups})
    pre_max, len_max = max(setup.pre_contact), max(setup.lengths)
    step_m = next(n for n in nuis if n.name == "phase").std * np.sqrt(12.0)
    out: dict = {}
    for ph in range(PHASES):
        shifted = [Nuisance(n.name, n.group, step_m * (ph + 0.5) / PHASES, n.std) if n.name == "phase"
                   else n for n in nuis]
        J = jacobians(prof, shifted, float(mass), float(mu), pre_max, len_max, setup.threads, setup.speed_mps)
        if J is None:
            return None
        for pre in setup.pre_contact:
            for length in setup.lengths:
                Jp = J[pre_max - pre: pre_max - 3 + length]
                sinv = np.linalg.inv(ar2_covariance(setup.sigma_mps, float(prof.get("noise_ar1")),
                                                    float(prof.get("noise_ar2")), len(Jp)))
                for case, keep in cases.items():
                    priors = [("", None)]
                    if label_prior is not None and case in ("noise_only", "noise_and_all_nuisances"):
                        priors.append(("+label_prior", label_prior))
                    for tag, lp in priors:
                        c = crb(Jp, sinv, prior, keep, lp)
                        acc = out.setdefault((f"pre_contact_{pre}_length_{length}", case + tag), np.zeros((2, 2)))
                        acc += c / PHASES
    return out


def cell_bounds(setup: Setup, cell: str, grid: tuple[int, int]) -> tuple[dict, int]:
    """Mean CRB variances of one cell as NRMSE, per (window, case); and the grid points that failed."""
    (m_lo, m_hi), (u_lo, u_hi) = CELLS[cell]
    masses = np.linspace(m_lo, m_hi, grid[0] + 2)[1:-1]
    mus = np.linspace(u_lo, u_hi, grid[1] + 2)[1:-1]
    label_prior = np.array([m_hi - m_lo, u_hi - u_lo]) / np.sqrt(12.0) if cell == "seen" else None
    sums: dict = {}
    failed = 0
    for mass in masses:
        for mu in mus:
            point = point_variances(setup, float(mass), float(mu), label_prior)
            if point is None:
                failed += 1
                continue
            for key, c in point.items():
                acc = sums.setdefault(key, np.zeros(3))
                acc += [c[0, 0], c[1, 1], 1.0]
    out: dict = {"grid_mass_kg": masses.round(3).tolist(), "grid_mu": mus.round(3).tolist()}
    for (window, case), (vm, vu, n) in sorted(sums.items()):
        out.setdefault(window, {})[case] = {"nrmse_mass": float(np.sqrt(vm / n) / MASS_RANGE_KG),
                                            "nrmse_mu": float(np.sqrt(vu / n) / MU_RANGE)}
    return out, failed


def at_point(setup: Setup, mass: float, mu: float) -> dict:
    """One push's bound at (m, μ) in label units: std of m (kg, and % of m) and of μ. Also what a Bayes
    estimator trained on the seen domain (a Gaussian of its mean and spread) reads there on average:
    with C its error covariance and Σ0 the prior's, E[θ̂] = θ − C Σ0⁻¹ (θ − θ0), the pull toward the
    middle of the training range that weak information forces on any estimator that uses its prior."""
    (m_lo, m_hi), (u_lo, u_hi) = CELLS["seen"]
    prior_mean = np.array([(m_lo + m_hi) / 2, (u_lo + u_hi) / 2])
    prior_std = np.array([m_hi - m_lo, u_hi - u_lo]) / np.sqrt(12.0)
    point = point_variances(setup, mass, mu, prior_std)
    if point is None:
        return {"mass_kg": mass, "mu": mu, "failed": True}
    out: dict = {"mass_kg": mass, "mu": mu}
    theta = np.array([mass, mu])
    for (window, case), c in sorted(point.items()):
        if case in ("noise_only", "noise_and_all_nuisances"):
            out.setdefault(window, {})[case] = {"std_mass_kg": float(np.sqrt(c[0, 0])),
                                                "std_mass_pct": float(100 * np.sqrt(c[0, 0]) / mass),
                                                "std_mu": float(np.sqrt(c[1, 1]))}
        elif case == "noise_and_all_nuisances+label_prior":
            expected = theta - c @ ((theta - prior_mean) / prior_std ** 2)
            out.setdefault(window, {})["bayes_with_seen_prior"] = {
                "expected_mass_kg": float(expected[0]), "mass_bias_pct": float(100 * (expected[0] - mass) / mass),
                "expected_mu": float(expected[1]), "mu_bias": float(expected[1] - mu),
                "std_mass_kg": float(np.sqrt(c[0, 0])), "std_mu": float(np.sqrt(c[1, 1]))}
    return out


def _area(cell: str) -> float:
    (m_lo, m_hi), (u_lo, u_hi) = CELLS[cell]
    return (m_hi - m_lo) * (u_hi - u_lo)


def pooled_ood(cells: dict) -> dict:
    """D_OOD as Table I pools it: labels are uniform over the label space, so each OOD cell weighs
    by its area."""
    names = ("ood_m", "ood_mu", "ood_m_mu")
    w = np.array([_area(c) for c in names])
    out: dict = {}
    for window, cases in cells["ood_m"].items():
        if not window.startswith("pre_contact"):
            continue
        for case in cases:
            for key in ("nrmse_mass", "nrmse_mu"):
                v = np.array([cells[c][window][case][key] ** 2 for c in names])
                out.setdefault(window, {}).setdefault(case, {})[key] = float(np.sqrt(w @ v / w.sum()))
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--grid", type=int, nargs=2, default=[4, 3], metavar=("N_MASS", "N_MU"))
    p.add_argument("--cells", nargs="*", default=["seen"], choices=list(CELLS))
    p.add_argument("--pre-contact", type=int, nargs="+", default=[3],
                   help="pre-contact samples the estimator sees (3 = the model window)")
    p.add_argument("--length", type=int, nargs="+", default=[DEFAULT_WINDOW_LENGTH],
                   help="window lengths in samples from 3 before contact (60 = the model window)")
    p.add_argument("--at", type=float, nargs=2, action="append", default=[], metavar=("MASS_KG", "MU"),
                   help="also report one push's bound at this (m, μ), in kg and μ (repeatable)")
    p.add_argument("--speed", type=float, default=0.08,
                   help="push speed in m/s (0.08 = the dataset's); the sensor noise is kept as fitted at 0.08")
    p.add_argument("--randomize", default="default")
    p.add_argument("--threads", type=int, default=0)
    p.add_argument("--json-out")
    args = p.parse_args(argv)
    if min(args.grid) < 1 or not 0 < args.speed <= 0.5:
        p.error(f"--grid needs at least 1 x 1 and --speed must be in (0, 0.5] m/s (got {args.grid}, {args.speed})")
    if min(args.pre_contact) < 3 or min(args.length) < DEFAULT_WINDOW_LENGTH:
        p.error(f"--pre-contact must be >= 3 and --length >= {DEFAULT_WINDOW_LENGTH} samples (the model window)")
    try:
        return _run(args)
    except PhyPushError as exc:  # a bad randomization file, a profile the simulator refuses: one line
        print(f"{p.prog}: error: {exc}", file=sys.stderr)
        return 2


def _run(args) -> int:
    profile = default_profile()
    rz = load_randomization(args.randomize)
    noise_scale = rz.get("noise_sigma_mps")
    s_lo, s_hi = (noise_scale.lo[0], noise_scale.hi[0]) if noise_scale is not None else (1.0, 1.0)
    e_s2 = (s_hi ** 3 - s_lo ** 3) / (3 * (s_hi - s_lo)) if s_hi > s_lo else s_lo ** 2
    step_m = args.speed * float(profile.get("speed_scale")) * SAMPLE_PERIOD_S
    nuis = nuisances(rz, profile, 0.15, step_m)
    setup = Setup(profile, nuis, sorted({n.group for n in nuis}),
                  float(profile.get("noise_sigma_mps")) * float(np.sqrt(e_s2)), args.pre_contact, args.length,
                  args.threads, args.speed)
    out = {"benchmark": "information_bound", "cores": os.cpu_count(), "python": platform.python_version(),
           "numpy": np.__version__, "mujoco": _mujoco_version(), "randomization": rz.name,
           "noise_sigma_mm_s": 1e3 * float(profile.get("noise_sigma_mps")), "noise_scale_E_s2": e_s2,
           "speed_mps": args.speed,
           "phases": PHASES, "n_nuisances": len(nuis), "normalisation": [MASS_RANGE_KG, MU_RANGE], "cells": {}}
    for cell in args.cells:
        bounds, failed = cell_bounds(setup, cell, tuple(args.grid))
        out["cells"][cell] = {"failed_points": failed, **bounds}
    if args.at:
        out["points"] = [at_point(setup, m, mu) for m, mu in args.at]
    ood = [c for c in ("ood_m", "ood_mu", "ood_m_mu") if c in out["cells"]]
    if len(ood) == 3:
        out["ood"] = pooled_ood(out["cells"])
    text = json.dumps(out, indent=1)
    if args.json_out:
        with open(args.json_out, "w") as f:
            f.write(text + "\n")
    print(text)
    return 0


def _mujoco_version() -> str:
    import mujoco

    return mujoco.__version__


if __name__ == "__main__":
    sys.exit(main())
