"""`phypush-data export`: write a dataset in a standard layout other tools read (LeRobot v3)."""
from __future__ import annotations

from pathlib import Path

from phypush_cli.common import EXIT_OK, add_command, print_json, progress_bar

EXAMPLES = """
  phypush-data export lerobot datasets/sim --out exports/sim-lerobot
  phypush-data export lerobot datasets/sim --out exports/sim-lerobot --license CC-BY-4.0 --overwrite
  lerobot-doctor check exports/sim-lerobot        # LeRobot's validator (pip install -e '.[share]')
  phypush-data import lerobot exports/sim-lerobot --out recordings/from-lerobot   # and back
"""

LEROBOT_DESCRIPTION = (
    "Write DATASET as a LeRobot v3 dataset (codebase_version v3.0, the layout of LeRobot 0.6.1): one episode per "
    "push at the dataset's sample rate as fps; features observation.state = [EE velocity, its command] along the "
    "push axis, action = the command, observation.x_ee_m, the labels mass_kg and mu as constant per-frame features "
    "(and as episode metadata with every other PhyPush episode column), and the simulator's object velocity, "
    "acceleration and forces (sim.*) when every push has them. Also meta/info.json, meta/stats.json, "
    "meta/tasks.parquet, meta/episodes/, a dataset card and meta/phypush.json (units, provenance). A dataset "
    "without a licence is refused unless --license is given. The folder is written beside --out and renamed "
    "into place.")


def register(subparsers) -> None:
    p = add_command(subparsers, "export", help="export a dataset for other tools (lerobot)",
                    description="Export a dataset in a standard layout other tools read.", examples=EXAMPLES)
    sub = p.add_subparsers(title="formats", metavar="FORMAT")
    q = add_command(sub, "lerobot", help="a LeRobot v3 dataset, one episode per push",
                    description=LEROBOT_DESCRIPTION, examples=EXAMPLES)
    q.add_argument("dataset", type=Path, metavar="DATASET", help="PhyPush dataset folder")
    q.add_argument("--out", type=Path, required=True, metavar="DIR", help="folder of the LeRobot dataset")
    q.add_argument("--license", metavar="SPDX", help="licence of the exported data (required when DATASET has none)")
    q.add_argument("--overwrite", action="store_true", help="replace an earlier export at --out")
    q.add_argument("--json", action="store_true", help="print one JSON report")
    q.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    q.set_defaults(func=run_lerobot)
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])


def run_lerobot(args) -> int:
    from phypush_data.export import export_lerobot

    bar = None if args.no_progress or args.json else progress_bar(total=None, desc="export", unit="push")
    try:
        report = export_lerobot(args.dataset, args.out, license=args.license, overwrite=args.overwrite,
                                progress=bar.update if bar is not None else None)
    finally:
        if bar is not None:
            bar.close()
    if args.json:
        print_json(report.to_dict())
        return EXIT_OK
    print(f"{report.out}: LeRobot v3 dataset, {report.episodes} episodes, {report.frames} frames at {report.fps} fps, "
          f"{len(report.data_files)} data file(s), licence {report.license} ({report.seconds:.1f} s)")
    print(f"  features: {', '.join(report.features)}")
    if report.omitted_signals:
        print(f"  left out (not in every push): {', '.join(report.omitted_signals)}")
    return EXIT_OK
