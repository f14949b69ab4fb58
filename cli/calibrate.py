"""`phypush-data calibrate`: score a robot profile against labelled real pushes, and fit it."""
from __future__ import annotations

import argparse
from pathlib import Path

from phypush_data.engine import ADDRESS_HELP, ENGINE_HELP, Engine
from phypush_cli.common import EXIT_OK, add_command, positive_int, print_json, progress_bar

EXAMPLES = """
  phypush-data calibrate real-franka/calibration                       # score the default profile
  phypush-data calibrate real-franka/calibration --report cal/ --json   # + report.json, calibration.png
  phypush-data calibrate real-franka/calibration --fit --out lab.toml   # fit, leave-one-condition-out
  phypush-data calibrate recordings/real/ --fit --params speed_scale,joint_armature_kgm2 --out lab.toml
  phypush-data calibrate real-franka/calibration --fit --out lab.toml --engine ray  # the fits side by side
  phypush-data record sim --profile lab.toml --n 1000 --out sim/        # then simulate with it
"""

DESCRIPTION = (
    "Compares labelled real pushes with the simulator. REAL is a folder in the published Franka layout "
    "(ground_truth.csv, iterK_*.csv), a folder of such folders, or PhyPush recordings (.mcap, or a folder of "
    "them) whose pushes carry mass and μ labels; pushes are grouped into conditions by their labels. Each "
    "condition is simulated at exactly its labels (--phases pushes, contacts at evenly spaced phases of the "
    "10 ms clock), and real and simulated pushes go through the same window rule and the same 3-sample "
    "smoothing. Per condition it reports the mean-trace RMSE over the model window, the simulated trace's "
    "change for μ ± 0.1 and mass + 20 %, the noise-corrected gap √(RMSE² − σ²/n) over the smaller μ change "
    "(ratio), and the shape figures (pre-contact speed, dip depth and time, plateau, recovery, overshoot), "
    "and the RMSE before contact (lead), where the arm moves alone. It fits an AR(2) noise model to the real "
    "steady motion, and splits that motion of whole pushes into the ripple every push shares (the arm along its "
    "path: it does not average out of a real mean) and each push's own noise. --fit searches the --params of the profile for "
    "the smallest summed squared RMSE (bounded by the parameters' ranges, deterministic) and scores each "
    "condition fitted on the others (leave-one-out). --out writes the profile (fitted values, the noise model "
    "and a [fitted_on] record). Bad input (a folder without labels, an unreadable profile) is one line, exit 2.")


def _params(text: str) -> tuple[str, ...]:
    names = tuple(t.strip() for t in text.split(",") if t.strip())
    if not names:
        raise argparse.ArgumentTypeError("give at least one parameter name")
    return names


def register(subparsers) -> None:
    from phypush_data.calibrate.fit import DEFAULT_PARAMS

    p = add_command(subparsers, "calibrate", help="score or fit a robot profile against labelled real pushes",
                    description=DESCRIPTION, examples=EXAMPLES)
    p.add_argument("real", nargs="+", type=Path, metavar="REAL", help="labelled real pushes (see above)")
    p.add_argument("--profile", type=Path, metavar="P.toml", help="profile to score and start from (default: "
                   "the shipped Franka profile)")
    p.add_argument("--fit", action="store_true", help="fit --params and report leave-one-condition-out scores")
    p.add_argument("--params", type=_params, default=DEFAULT_PARAMS, metavar="A,B,...",
                   help="profile parameters to fit: NAME (a vector name scales the whole vector), NAME[i] (one "
                        f"joint, 0-based). Default: {','.join(DEFAULT_PARAMS)}")
    p.add_argument("--method", choices=("nelder-mead", "least-squares"), default="nelder-mead",
                   help="search method (default nelder-mead)")
    p.add_argument("--max-evals", type=positive_int, default=200, metavar="N",
                   help="simulator evaluations per fit (default 200; each simulates every condition once)")
    p.add_argument("--no-loo", action="store_true", help="skip the leave-one-condition-out fits")
    p.add_argument("--phases", type=positive_int, default=8, metavar="N",
                   help="simulated pushes per condition and variant (default 8)")
    p.add_argument("--scan-mu", action="store_true",
                   help="also find, per condition at its labelled mass, the μ whose simulated trace fits the real "
                        "one best (0.01 steps): a close fit there means the shape is right and the μ label differs")
    p.add_argument("--read-traces", action="store_true",
                   help="also give the simulator's own (m, μ) reading of each condition's real mean trace, what a "
                        "perfect simulation-trained estimator would read (a few minutes)")
    p.add_argument("--noise-draws", type=int, default=0, metavar="N",
                   help="also cut each simulated push N times with the fitted real sensor noise added, the window "
                        "re-found on each copy, as on a real push (default 0: the clean pushes)")
    p.add_argument("--threads", type=int, default=0, metavar="N", help="simulator threads (default 0: all cores)")
    p.add_argument("--engine", choices=("local", "ray"), default="local", help=ENGINE_HELP + "; with ray, each fit "
                   "of --fit (all conditions, and each leave-one-out fold) is one task with 1 thread")
    p.add_argument("--address", metavar="ADDR", help=ADDRESS_HELP)
    p.add_argument("--name", metavar="NAME", help="name of the written profile (default: the start's, "
                   "+ _fitted after --fit)")
    p.add_argument("--out", type=Path, metavar="PROFILE.toml", help="write the profile here (needed with --fit)")
    p.add_argument("--report", type=Path, metavar="DIR", help="write report.json and calibration.png here")
    p.add_argument("--json", action="store_true", help="print the whole report as JSON")
    p.set_defaults(func=run)


def _check_writable(path: Path, what: str) -> None:
    """Fail before the simulations, not after them: the profile's folder must exist (it is not
    created), the report folder may be created."""
    from phypush_data.errors import InputError

    if what == "file":
        if path.is_dir():
            raise InputError("is a folder; --out takes a .toml file name", path=path)
        if not path.parent.is_dir():
            raise InputError(f"cannot write the profile: {path.parent} is not a folder", path=path)
        return
    parent = path
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise InputError(f"cannot write the report here: {parent} is not a folder", path=path)


def _print_text(result, d: dict, written: dict) -> None:
    def table(title: str, reports: list[dict]) -> None:
        print(title)
        print(f"  {'condition':34s} {'n':>3s} {'RMSE':>6s} {'gap':>6s} {'Δμ-':>6s} {'Δμ+':>6s} {'Δm':>6s} "
              f"{'ratio':>6s} {'lead':>6s}   (mm/s; lead: RMSE before contact)")
        for r in reports:
            s = r["sensitivity_mm_s"]
            print(f"  {r['condition'][:34]:34s} {r['n_real']:3d} {r['rmse_mm_s']:6.2f} {r['corrected_gap_mm_s']:6.2f} "
                  f"{s.get('mu_minus', float('nan')):6.2f} {s.get('mu_plus', float('nan')):6.2f} "
                  f"{s.get('mass_plus', float('nan')):6.2f} {r['ratio_gap_over_mu_sensitivity'] or float('nan'):6.2f} "
                  f"{r.get('lead_rmse_mm_s', float('nan')):6.2f}")

    def shape(reports: list[dict]) -> None:
        print("  shape, real / sim (mm/s, ms): pre-contact speed, dip, dip time, plateau, overshoot")
        for r in reports:
            a, b = r["features_real"], r["features_sim"]
            cells = [f"{a[k] or float('nan'):.1f}/{b[k] or float('nan'):.1f}"
                     for k in ("pre_contact_mm_s", "dip_mm_s", "dip_time_ms", "plateau_ms", "overshoot_mm_s")]
            print(f"  {r['condition'][:34]:34s} " + "  ".join(cells))

    table(f"start profile {result.start_profile.name}", d["start"]["conditions"])
    shape(d["start"]["conditions"])
    noise = d["noise_model"]
    if noise:
        print(f"noise model: σ {noise['sigma_mm_s']:.2f} mm/s, φ1 {noise['phi1']:.3f}, φ2 {noise['phi2']:.3f} "
              f"(lag-1 {noise['lag1']:.2f}, lag-2 {noise['lag2']:.2f}; {noise['samples']} samples)")
    if d.get("best_mu"):
        print("best μ at the labelled mass (start profile): condition, label → best, RMSE at label → at best (mm/s)")
        for b in d["best_mu"]:
            print(f"  {b['condition'][:34]:34s} {b['mu_label']:.3f} → {b['mu_best']:.2f}   "
                  f"{b['rmse_label_mm_s']:.2f} → {b['rmse_best_mm_s']:.2f}")
    if d.get("simulator_reading"):
        print("what the simulator reads from each real mean trace (start profile): m (error), μ (error), RMSE")
        for r in d["simulator_reading"]:
            edge = "  (at the scan's edge: a bound)" if r["at_edge"] else ""
            print(f"  {r['condition'][:34]:34s} {r['mass_kg']:.3f} kg ({r['mass_error_pct']:+.0f} %)  "
                  f"μ {r['mu']:.2f} ({r['mu_error']:+.3f})  {r['rmse_mm_s']:.2f} mm/s{edge}")
    ripple = d.get("approach_ripple")
    if ripple:
        print(f"approach ripple, the same in every push: {ripple['common_rms_mm_s']:.2f} mm/s RMS (split-half r "
              f"{ripple['split_half_correlation']:.2f}); each push about it: σ {ripple['residual_sigma_mm_s']:.2f} mm/s, "
              f"lag-1 {ripple['residual_lag1']:.2f} ({ripple['pushes']} whole pushes)")
    if "fit" in d:
        f = d["fit"]
        print(f"fit ({f['method']}, {f['evaluations']} evaluations): cost {f['start_cost_mm2']:.2f} → "
              f"{f['cost_mm2']:.2f} (mm/s)²")
        for k, v in f["values"].items():
            shown = (f"× {f['scale_factors'][k]:.4g}: " + ", ".join(f"{x:.4g}" for x in v)) if isinstance(v, list) \
                else f"{v:.4g}"
            print(f"  {k} = {shown}")
        table("fitted profile", f["conditions"])
        shape(f["conditions"])
    if "leave_one_out" in d:
        print("leave one condition out (fitted on the others, scored on it):")
        for h in d["leave_one_out"]["conditions"]:
            print(f"  {h['held_out'][:34]:34s} RMSE {h['rmse_mm_s']:.2f} mm/s, ratio {h['ratio'] or float('nan'):.2f}")
    for w in d["warnings"]:
        print(f"warning: {w}")
    for what, path in written.items():
        print(f"{what}: {path}")


def run(args) -> int:
    from phypush_data.calibrate import CalibrationOptions, calibrate, write_report
    from phypush_data.calibrate.calibration import report_dict
    from phypush_data.errors import InputError
    from phypush_data.robot import default_profile, load_profile, save_profile

    engine = Engine.from_args(args.engine, args.address)  # a missing Ray install: one line, before any work
    if args.fit and args.out is None:
        raise InputError("--fit needs --out PROFILE.toml for the fitted profile")
    if args.threads < 0 or args.noise_draws < 0:
        raise InputError(f"--threads and --noise-draws must be ≥ 0, got {args.threads}, {args.noise_draws}")
    if args.out is not None:
        _check_writable(args.out, "file")
    if args.report is not None:
        _check_writable(args.report, "folder")
    profile = load_profile(args.profile) if args.profile is not None else default_profile()
    options = CalibrationOptions(phases=args.phases, fit=args.fit, params=tuple(args.params), method=args.method,
                                 max_evals=args.max_evals, leave_one_out=not args.no_loo, nthread=args.threads,
                                 noise_draws=args.noise_draws, scan_mu=args.scan_mu,
                                 read_traces=args.read_traces, name=args.name)
    bar = progress_bar(total=None, desc="calibrate", unit="sim")
    with bar:
        def advance(n: int, total: int) -> None:
            if bar.total != total:
                bar.total = total
                bar.refresh()
            bar.update(n)

        result = calibrate(args.real, profile, options, progress=advance, engine=engine)
    written = {}
    if args.out is not None:
        written["profile"] = save_profile(result.profile, args.out)
    if args.report is not None:
        written.update(write_report(result, args.report))
    d = report_dict(result)
    if args.json:
        d["written"] = {k: str(v) for k, v in written.items()}
        print_json(d)
    else:
        _print_text(result, d, written)
    return EXIT_OK
