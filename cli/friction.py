"""`phypush-data friction`: ground-truth friction measurements."""
from __future__ import annotations

from phypush_cli.common import add_command, print_json

EXAMPLES = """
  phypush-data friction incline --theta 33 --distance 1.07 --times 0.91 0.93 0.90
  phypush-data friction incline --theta 31.5 --distance 0.75 --times 1.10 1.12 1.08 --json
"""


def register(subparsers) -> None:
    p = add_command(subparsers, "friction", help="ground-truth friction (inclined plane)",
                    description="Measure the kinetic friction coefficient μ for labelling real pushes.",
                    examples=EXAMPLES)
    sub = p.add_subparsers(title="methods", metavar="METHOD")
    q = add_command(sub, "incline", help="μ from timed slides down a ramp",
                    description="μ = tan θ − 2d / (g t² cos θ) per trial (object released from rest slides d "
                                "metres in t seconds down a ramp at θ degrees); prints each trial, the mean and "
                                "the sample std (n/a, JSON null, for a single trial). Rejects t ≤ 0, d ≤ 0, "
                                "θ outside (0°, 90°) and trials implying μ < 0. Attach the result to a real recording with "
                                "phypush_data.real.incline.incline_labels(InclineMeasurement(...)).",
                    examples=EXAMPLES)
    q.add_argument("--theta", type=float, required=True, metavar="DEG", help="ramp angle, degrees")
    q.add_argument("--distance", type=float, required=True, metavar="M", help="sliding distance, m")
    q.add_argument("--times", type=float, nargs="+", required=True, metavar="S", help="slide times, s")
    q.add_argument("--g", type=float, default=None, metavar="MPS2", help="gravity (default 9.81 m/s²)")
    q.add_argument("--json", action="store_true", help="print mu_mean, mu_std, mu_trials, ... as JSON")
    q.set_defaults(func=run)
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])


def run(args) -> int:
    from phypush_data.real.incline import GRAVITY_MPS2, measure

    result = measure(args.theta, args.distance, args.times, g_mps2=args.g if args.g is not None else GRAVITY_MPS2)
    if args.json:
        print_json(result.to_dict())
        return 0
    print(f"incline θ = {args.theta:g}°, d = {args.distance:g} m, g = {result.g_mps2:g} m/s²")
    for i, (t, mu) in enumerate(zip(args.times, result.mu_trials), 1):
        print(f"  trial {i:2d}: t = {t:.3f} s  μ = {mu:.4f}")
    if result.mu_std is None:  # one trial: no spread to report
        print(f"  μ = {result.mu_mean:.4f} (std n/a: a single trial; repeat the slide for a spread)")
    else:
        print(f"  μ = {result.mu_mean:.4f} ± {result.mu_std:.4f} (sample std; standard error {result.mu_sem:.4f}, "
              f"{len(result.mu_trials)} trials)")
    return 0
