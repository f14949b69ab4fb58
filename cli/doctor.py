"""`phypush-data doctor`: diagnose a damaged recording; `--recover` writes a repaired copy."""
from __future__ import annotations

from pathlib import Path

from phypush_cli.common import EXIT_OK, EXIT_PROBLEMS, add_command, print_json
from phypush_cli.inspect_cmd import add_limits_argument, limits_from
from phypush_data.recording.doctor import diagnose, recover

EXAMPLES = """
  phypush-data doctor crashed.mcap                       # one line per problem, exit 1 if any
  phypush-data doctor crashed.mcap --recover fixed.mcap  # keep every complete push, fully indexed
  phypush-data doctor big.mcap --max-chunk-mib 512       # chunks bigger than the 64 MiB default
"""


def register(subparsers) -> None:
    p = add_command(subparsers, "doctor", help="diagnose and repair a damaged recording",
                    description="Lists each problem of a recording on one line (exit 1 when there are "
                                "any). With --recover, writes a new, properly closed file holding every "
                                "complete push (written to a temporary name, then renamed).",
                    examples=EXAMPLES)
    p.add_argument("path", type=Path)
    p.add_argument("--recover", type=Path, metavar="OUT", help="write the repaired copy here")
    p.add_argument("--json", action="store_true")
    add_limits_argument(p)
    p.set_defaults(func=run)


def run(args) -> int:
    limits = limits_from(args)
    problems = diagnose(args.path, limits=limits)
    result: dict = {"path": str(args.path), "problems": problems}
    if args.recover is not None:
        repair = recover(args.path, args.recover, limits=limits)
        result["recovered"] = {"out": str(repair.out), "pushes_kept": repair.pushes_kept,
                               "pushes_lost": list(repair.pushes_lost)}
    if args.json:
        print_json(result)
    else:
        for problem in problems:
            print(f"{args.path}: {problem}")
        if not problems:
            print(f"{args.path}: no problems found")
        if args.recover is not None:
            r = result["recovered"]
            lost = f", lost incomplete push(es) {r['pushes_lost']}" if r["pushes_lost"] else ""
            print(f"wrote {r['out']}: {r['pushes_kept']} complete push(es){lost}")
    if args.recover is not None:
        return EXIT_OK
    return EXIT_PROBLEMS if problems else EXIT_OK
