"""`phypush-data import`: bring logs written by other tools into PhyPush recordings."""
from __future__ import annotations

from pathlib import Path

from phypush_cli.common import EXIT_OK, EXIT_PROBLEMS, add_command, print_json

EXAMPLES = """
  phypush-data import franka-csv logs/nolid_cube_0.498_green_rub --out recordings/real
  phypush-data import franka-csv logs/*/ --out recordings/real --overwrite --json
  phypush-data convert recordings/real --out datasets/real        # then as any recording
  phypush-data import lerobot exports/sim-lerobot --out recordings/from-lerobot
  phypush-data import lerobot exports/sim-lerobot --out recordings/from-lerobot --dataset datasets/from-lerobot
"""

LEROBOT_DESCRIPTION = (
    "Read a LeRobot v3 dataset written by `phypush-data export lerobot` back into MCAP recordings, one per "
    "original recording, one push per episode: labels and push metadata from the episode table, EE velocity, "
    "command, displacement and (simulation) object signals from the frames (float32 as LeRobot stores them), "
    "laid along the push direction. Joint states, orientations and the object pose are not in an export and are "
    "not invented. --dataset also converts the recordings into a PhyPush dataset with the export's licence.")

FRANKA_DESCRIPTION = (
    "Converts folders of the published Franka push logs (<object>_<mass kg>_<surface>/ with "
    "ground_truth.csv and per push iterK_<time>_full.csv, _100steps.csv, _metadata.csv) into one MCAP "
    "recording per folder, one push per iteration. Labels come from ground_truth.csv (μ None/N/A = unknown); "
    "the velocity is the full-rate v_y when _full.csv exists, else the 100-sample context; the published "
    "inference window is kept as a REFERENCE_WINDOW event. A bad push is skipped and reported with its file "
    "and line (exit 1); the folder's good pushes are still imported. Files are written atomically.")


def register(subparsers) -> None:
    p = add_command(subparsers, "import", help="import logs from other tools (franka-csv, lerobot)",
                    description="Import logs written by other tools as PhyPush recordings.", examples=EXAMPLES)
    sub = p.add_subparsers(title="formats", metavar="FORMAT")
    q = add_command(sub, "franka-csv", help="the published Franka push logs (CSV folders)",
                    description=FRANKA_DESCRIPTION, examples=EXAMPLES)
    q.add_argument("folders", nargs="+", type=Path, metavar="DIR", help="one folder per object-mass-surface condition")
    q.add_argument("--out", type=Path, required=True, metavar="DIR", help="folder for the .mcap recordings")
    q.add_argument("--overwrite", action="store_true", help="replace recordings that exist already")
    q.add_argument("--json", action="store_true", help="print one JSON report")
    q.set_defaults(func=run)
    r = add_command(sub, "lerobot", help="a LeRobot v3 export of PhyPush pushes",
                    description=LEROBOT_DESCRIPTION, examples=EXAMPLES)
    r.add_argument("folder", type=Path, metavar="DIR", help="the LeRobot dataset folder")
    r.add_argument("--out", type=Path, required=True, metavar="RECORDINGS", help="folder for the .mcap recordings")
    r.add_argument("--dataset", type=Path, metavar="DATASET", help="also convert them into this dataset folder")
    r.add_argument("--overwrite", action="store_true", help="replace recordings that exist already")
    r.add_argument("--json", action="store_true", help="print one JSON report")
    r.set_defaults(func=run_lerobot)
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])


def run(args) -> int:
    from phypush_data.real.franka_csv import import_folders

    results = import_folders(args.folders, args.out, overwrite=args.overwrite)
    skipped = sum(len(r.skipped) for r in results)
    if args.json:
        print_json({"folders": [r.to_dict() for r in results],
                    "pushes_imported": sum(len(r.pushes) for r in results), "pushes_skipped": skipped})
    else:
        for r in results:
            mu = f"μ {r.mu:g}" if r.mu is not None else "μ unknown"
            target = r.out if r.out is not None else "nothing written"
            print(f"{r.folder}: {len(r.pushes)} push(es) → {target} ({r.object_id} on {r.surface_id}, "
                  f"{r.mass_kg:g} kg, {mu}); {len(r.skipped)} skipped")
            for w in r.warnings:
                print(f"  warning: {w}")
            for s in r.skipped:
                print(f"  skipped iter{s.iteration}: {s.reason}")
            for push in r.pushes:
                if push.flags:
                    print(f"  iter{push.iteration}: flags {', '.join(push.flags)}")
    return EXIT_PROBLEMS if skipped else EXIT_OK


def run_lerobot(args) -> int:
    from phypush_data.export import import_lerobot
    from phypush_data.export.lerobot_import import read_export

    report = import_lerobot(args.folder, args.out, overwrite=args.overwrite)
    out = report.to_dict()
    if args.dataset is not None:
        from phypush_data.convert import convert

        licence = read_export(args.folder)[1].get("license")
        conv = convert(report.recordings, args.dataset, license=licence)
        out["dataset"] = {"out": str(conv.out), "content_id": conv.content_id, "episodes": conv.counts["episodes"]}
    if args.json:
        print_json(out)
        return EXIT_OK
    print(f"{report.source}: {report.pushes} push(es), {report.frames} samples → {len(report.recordings)} "
          f"recording(s) in {report.out}")
    if args.dataset is not None:
        print(f"  converted into {out['dataset']['out']} (content id {out['dataset']['content_id']})")
    else:
        print(f"  next: phypush-data convert {report.out} --out DATASET")
    return EXIT_OK
