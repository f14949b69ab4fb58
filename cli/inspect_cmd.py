"""`phypush-data inspect`: what a recording or dataset holds and whether it is healthy."""
from __future__ import annotations

from pathlib import Path

from phypush_cli.common import EXIT_OK, EXIT_PROBLEMS, add_command, positive_int, print_json
from phypush_data.errors import InputError, RecordingError
from phypush_data.recording.inspect import describe_recording
from phypush_data.recording.limits import DEFAULT_LIMITS, ReadLimits

PLOT_SUFFIXES = (".png", ".pdf", ".svg")  # formats the figure code writes without extra backends

EXAMPLES = """
  phypush-data inspect recordings/sample.mcap
  phypush-data inspect recordings/sample.mcap --json | jq .integrity
  phypush-data inspect sim_out/                      # every .mcap in a folder
  phypush-data inspect my_dataset/                   # a converted dataset: counts and content id
  phypush-data inspect my_dataset/ --plot fig.png    # static figure (matplotlib)
  phypush-data inspect big.mcap --max-chunk-mib 512  # a file whose chunks exceed the 64 MiB default

exit status: 0 healthy, 1 a recording is DAMAGED (its intact pushes are still listed), 2 error
"""


def register(subparsers) -> None:
    p = add_command(subparsers, "inspect", help="describe a recording or dataset",
                    description="Channels with message counts and rates, time span, pushes with their "
                                "labels, and integrity (summary present, CRCs, truncation).",
                    examples=EXAMPLES)
    p.add_argument("path", type=Path, help="an .mcap recording, a folder of them, or a dataset folder")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--plot", type=Path, metavar="OUT.png",
                   help="also write a static figure (.png, .pdf or .svg) into an existing folder")
    add_limits_argument(p)
    p.set_defaults(func=run)


def add_limits_argument(p) -> None:
    """``--max-chunk-mib``, shared with doctor: raise the reader's memory caps for genuine big files."""
    p.add_argument("--max-chunk-mib", type=positive_int, metavar="MIB",
                   help=f"largest chunk, record and decompressed chunk a recording may hold, in MiB "
                        f"(default {DEFAULT_LIMITS.max_decompressed_bytes >> 20}); bigger ones are "
                        "reported as damage")


def limits_from(args) -> ReadLimits:
    return DEFAULT_LIMITS if args.max_chunk_mib is None else ReadLimits.with_chunk_mib(args.max_chunk_mib)


def _check_plot_target(out: Path) -> None:
    """Refuse before any work: a typo must not create folders or write a file somewhere else."""
    if out.suffix.lower() not in PLOT_SUFFIXES:
        raise InputError(f"--plot needs a file name ending in {', '.join(PLOT_SUFFIXES)}", path=out)
    if out.is_dir():
        raise InputError("--plot names a folder, expected a file name", path=out)
    parent = out.parent
    if not parent.is_dir():
        raise InputError(f"--plot: folder {parent} does not exist", path=out,
                         hint=f"create it first (mkdir -p {parent}) or pick another place")


def _describe(path: Path, limits: ReadLimits) -> dict:
    if path.is_dir() and (path / "meta" / "info.json").exists():
        from phypush_data.dataset import describe  # dataset folders need neither MCAP nor MuJoCo

        return _with_provenance(describe(path), path)
    if path.is_dir():
        files = sorted(path.glob("*.mcap"))
        if not files:
            raise InputError("folder holds no .mcap recordings and no dataset (meta/info.json)", path=path)
        parts, unreadable = [], []
        for file in files:  # one file with nothing to salvage must not hide the others
            try:
                parts.append(describe_recording(file, limits=limits))
            except RecordingError as exc:
                unreadable.append({"path": str(file), "error": str(exc)})
        damaged = [p["path"] for p in parts if p["integrity"]["problems"]] + [u["path"] for u in unreadable]
        return {"path": str(path), "kind": "recording_folder", "files": parts, "unreadable_files": unreadable,
                "pushes": sum(p["pushes"] for p in parts),
                "channels": _merge_channels(parts),
                "integrity": {"ok": not damaged, "damaged_files": damaged}}
    return describe_recording(path, limits=limits)


def _with_provenance(d: dict, path: Path) -> dict:
    """Creator, citation and a loud licence warning: data without a licence cannot be shared
    safely (``export`` refuses it), so the user hears it on every inspect."""
    from phypush_data.dataset.format import UNSPECIFIED_LICENSE, read_info

    info = read_info(path)
    licence = str(d.get("license") or UNSPECIFIED_LICENSE)
    d["license"] = licence
    d["creator"], d["citation"] = info.get("creator"), info.get("citation")
    d["license_specified"] = licence != UNSPECIFIED_LICENSE
    d["license_warning"] = None if d["license_specified"] else (
        f"{path}: no licence: others may not be allowed to use or share this data; re-run convert with "
        "--license SPDX (e.g. CC-BY-4.0), and `export` refuses it without --license")
    return d


def _damaged(d: dict) -> bool:
    if d["kind"] == "recording":
        return bool(d["integrity"]["problems"])
    if d["kind"] == "recording_folder":
        return not d["integrity"]["ok"]
    return False  # datasets are checked by their manifest (verify), not here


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
    prof, rand = s.get("robot_profile"), s.get("randomization")
    if prof is not None:
        how = (f"randomized with {rand['name']} (id {rand['id']}, sensor noise {'on' if rand['sensor_noise'] else 'off'}"
               f"; {s['randomized_pushes']} push(es) carry their draws)") if rand else "not randomized"
        print(f"  robot profile {prof['name']} (id {prof['id']}), {how}")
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
    if args.plot is not None:
        _check_plot_target(args.plot)
    d = _describe(args.path, limits_from(args))
    if args.plot is not None:
        from phypush_data.replay.plots import plot_path  # matplotlib only when asked

        d["plot"] = str(plot_path(args.path, args.plot).resolve())
    if args.json:
        print_json(d)
    elif d["kind"] == "recording":
        _print_recording(d)
    elif d["kind"] == "recording_folder":
        for part in d["files"]:
            _print_recording(part)
        for bad in d["unreadable_files"]:
            print(f"UNREADABLE: {bad['error']}")
        n_files = len(d["files"]) + len(d["unreadable_files"])
        print(f"{d['pushes']} complete pushes in {n_files} files"
              + (f", {len(d['integrity']['damaged_files'])} damaged" if d["integrity"]["damaged_files"] else ""))
    else:
        from phypush_data.dataset import format_description

        print(format_description(d))
        if d.get("creator") or d.get("citation"):
            print(f"  creator {d.get('creator') or '-'}; citation: {d.get('citation') or '-'}")
        if d.get("license_warning"):
            print(f"WARNING: {d['license_warning']}")
    if "plot" in d and not args.json:
        print(f"wrote figure {d['plot']}")
    return EXIT_PROBLEMS if _damaged(d) else EXIT_OK
