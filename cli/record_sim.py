"""`phypush-data record sim`: simulate pushes in MuJoCo and write them as MCAP shards."""
from __future__ import annotations

import argparse
import sys

from phypush_cli.common import EXIT_OK, add_command, print_json

EXAMPLES = """
  phypush-data record sim --n 1000 --out sim/                    # Panda, free cube, all cores
  phypush-data record sim --n 31759 --out full/ --seed 42 --json # the paper-sized dataset
  phypush-data record sim --n 200 --out quick/ --scene slider --contact planar
  phypush-data record sim --n 500 --out heavy/ --mass-range 2 3 --mu-range 0.5 0.7
  phypush-data record sim --n 1000 --out sim/                    # rerun: finishes missing shards only
"""

DESCRIPTION = """Simulate single pushes of a 15 cm cube (mass and friction drawn per push, reproducible
from --seed and the push id) and write them to DIR as shard-00000.mcap, ... (256 pushes each)
plus DIR/sim_config.json. Rerunning the same command after an interruption completes only the
missing shards, with identical results; a different config for an existing DIR is refused.
Pushes that never touch the cube, tip it over or go unstable are kept, marked failed, and
counted in the summary."""


def register(subparsers) -> None:
    p = add_command(subparsers, "sim", help="simulate pushes in MuJoCo", description=DESCRIPTION,
                    examples=EXAMPLES)
    p.add_argument("--n", type=int, required=True, metavar="N", help="number of pushes")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (created; resumed if it exists)")
    p.add_argument("--scene", choices=("panda", "slider"), default="panda",
                   help="panda: Franka arm with joint impedance (default); slider: one-joint pusher")
    p.add_argument("--contact", choices=("contact", "planar"), default="contact",
                   help="contact: free cube on the table (default); planar: exact Coulomb joint friction")
    p.add_argument("--seed", type=int, default=0, help="generation seed (default 0)")
    p.add_argument("--workers", type=int, default=0, metavar="W", help="simulation threads (default: all cores)")
    p.add_argument("--mass-range", type=float, nargs=2, default=(0.2, 3.0), metavar=("A", "B"),
                   help="cube mass range in kg (default 0.2 3.0)")
    p.add_argument("--mu-range", type=float, nargs=2, default=(0.15, 0.7), metavar=("A", "B"),
                   help="table friction coefficient range (default 0.15 0.7)")
    p.add_argument("--speed", type=float, default=0.08, metavar="V", help="push speed in m/s (default 0.08)")
    p.add_argument("--shard-size", type=int, default=256, help=argparse.SUPPRESS)
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.set_defaults(func=run)


def run(args) -> int:
    from phypush_data.sim.generate import GenerateConfig, generate
    from phypush_data.sim.push import PushConfig
    from phypush_data.sim.scene import ContactMode, SceneKind

    push = PushConfig(scene=SceneKind(args.scene), contact=ContactMode(args.contact), speed_mps=args.speed,
                      mass_range_kg=tuple(args.mass_range), mu_range=tuple(args.mu_range))
    config = GenerateConfig(push=push, n_pushes=args.n, seed=args.seed, shard_size=args.shard_size)
    bar = None
    if not args.no_progress:
        from tqdm import tqdm

        bar = tqdm(total=config.n_pushes, unit="push", file=sys.stderr, desc="record sim", dynamic_ncols=True)

    def progress(done: int, total: int) -> None:
        if bar is not None:
            bar.update(done - bar.n)

    try:
        summary = generate(args.out, config, workers=args.workers, progress=progress)
    finally:
        if bar is not None:
            bar.close()
    if args.json:
        print_json(summary.to_dict())
    else:
        failed = ", ".join(f"{n} {reason}" for reason, n in summary.failures.items())
        print(f"{summary.n_pushes} pushes in {summary.out_dir} ({summary.n_ok} ok, {summary.n_failed} failed"
              f"{': ' + failed if failed else ''}); {summary.shards_written} shards written, "
              f"{summary.shards_resumed} resumed; {summary.n_simulated} simulated in {summary.seconds:.1f} s "
              f"({summary.to_dict()['pushes_per_s']:.1f} pushes/s, {summary.workers} workers)")
    return EXIT_OK
