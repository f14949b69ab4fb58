"""`phypush-data inspect`: what a recording or dataset holds and whether it is healthy."""
from __future__ import annotations

from pathlib import Path

from phypush_cli.common import add_command, print_json
from phypush_data.errors import InputError
from phypush_data.recording.inspect import describe_recording

EXAMPLES = """
  phypush-data inspect recordings/sample.mcap
  phypush-data inspect recordings/sample.mcap --json | jq .integrity
  phypush-data inspect sim_out/                      # every .mcap in a folder
  phypush-data inspect my_dataset/                   # a converted dataset: counts and content id
  phypush-data inspect my_dataset/ --plot fig.png    # static figure (matplotlib)
"""


def register(subparsers) -> None:
    p = add_command(subparsers, "inspect", help="describe a recording or dataset",
                    description="Channels with message counts and rates, time span, pushes with their "
                                "labels, and integrity (summary present, CRCs, truncation).",
                    examples=EXAMPLES)
    p.add_argument("path", type=Path, help="an .mcap recording, a folder of them, or a dataset folder")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--plot", type=Path, metavar="OUT.png", help="also write a static figure")
    p.set_defaults(func=run)


def _describe(path: Path) -> dict:
    if path.is_dir() and (path / "meta" / "info.json").exists():
        from phypush_data.dataset import describe  # dataset folders need neither MCAP nor MuJoCo

        return describe(path)
    if path.is_dir():
        files = sorted(path.glob("*.mcap"))
        if not files:
            raise InputError("folder holds no .mcap recordings and no dataset (meta/info.json)", path=path)
        parts = [describe_recording(f) for f in files]
        return {"path": str(path), "kind": "recording_folder", "files": parts,
                "pushes": sum(p["pushes"] for p in parts),
                "channels": _merge_channels(parts),
                "integrity": {"ok": all(not p["integrity"]["problems"] for p in parts),
                              "damaged_files": [p["path"] for p in parts if p["integrity"]["problems"]]}}
    return describe_recording(path)


def _merge_channels(parts: list[dict]) -> dict:
    out: dict[str, dict] = {}
    for part in parts:
        for topic, entry in part["channels"].items():
            slot = out.setdefault(topic, {"messages": 0, "schema": entry["schema"]})
            slot["messages"] += entry["messages"]
    return out


def _print_recording(d: dict) -> None:
    s, integ = d["session"], d["integrity"]
    print(f"{d['path']}: {s['source']} recording, robot {s['robot_model']}, {s['sample_rate_hz']:g} Hz, "
          f"format {s['format_version']}, written by phypush {s['software_version']}")
    print(f"  time span {d['time_span_s']:.2f} s, {d['pushes']} complete push(es), {d['failed_pushes']} flagged failed")
    for topic, c in d["channels"].items():
        rate = f"{c['rate_hz']:.1f} msg/s" if c.get("rate_hz") else "-"
        extra = f", {c['samples']} samples" if "samples" in c else ""
        extra += f" at {c['sample_rate_hz']:.1f} Hz" if c.get("sample_rate_hz") else ""
        print(f"  {topic:22s} {c['messages']:7d} msgs  {rate:>14s}  {c['schema']}{extra}")
    for p in d["push_list"]:
        mass = f"{p['mass_kg']:.3f} kg" if p["mass_kg"] is not None else "mass ?"
        mu = f"mu {p['mu']:.3f} ({p['mu_source']})" if p["mu"] is not None else "mu unknown"
        flag = f"  FAILED: {p['failure_reason']}" if p["status"] == "failed" else ""
        flags = f"  flags: {','.join(p['quality_flags'])}" if p["quality_flags"] else ""
        print(f"  push {p['push_id']:4d}: {p['object']} on {p['surface']}, {mass}, {mu}, {p['samples']} samples{flag}{flags}")
    state = "OK" if not integ["problems"] else "DAMAGED"
    print(f"  integrity: {state} (summary {'present' if integ['summary_present'] else 'missing'}, "
          f"CRCs {'ok' if integ['crc_ok'] else 'BAD'}, {'TRUNCATED' if integ['truncated'] else 'not truncated'})")
    for problem in integ["problems"]:
        print(f"    - {problem}")


def run(args) -> int:
    d = _describe(args.path)
    if args.plot is not None:
        from phypush_data.replay.plots import plot_path  # matplotlib only when asked

        plot_path(args.path, args.plot)
    if args.json:
        print_json(d)
    elif d["kind"] == "recording":
        _print_recording(d)
    elif d["kind"] == "recording_folder":
        for part in d["files"]:
            _print_recording(part)
        print(f"{d['pushes']} complete pushes in {len(d['files'])} files")
    else:
        from phypush_data.dataset import format_description

        print(format_description(d))
    return 0
