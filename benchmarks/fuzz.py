"""Fuzz the readers of files from other labs; prints JSON.

    python benchmarks/fuzz.py [--cases 10000] [--seconds 0] [--seed 0] [--targets recording,dataset,csv]

Each case mutates a good input (a small recording, a converted dataset, a folder in the published
Franka CSV layout) with a seeded mutation (byte flips, truncation, huge length fields, hostile
paths in the dataset's file lists, symlinks, stray files, broken line endings, bad numbers) and
runs what a user would run on it: read/inspect/recover a recording; open/verify/read a dataset;
import a CSV folder. A case passes when it ends in a result or a ``PhyPushError`` (the one-line
error the CLI prints). Anything else is a failure: another exception (a traceback), a case over
``--case-timeout`` seconds (a hang) or the process's peak RSS over ``--max-rss-mb``.
Exit code 0 when nothing failed, 1 otherwise.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import random
import resource
import shutil
import signal
import sys
import tempfile
import time
import traceback
from dataclasses import dataclass, field
from importlib.metadata import version
from pathlib import Path
from typing import Callable

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests" / "real"))  # the synthetic published-layout builder

from phypush_data.errors import PhyPushError  # noqa: E402

TARGETS = ("recording", "dataset", "csv")
HUGE_LENGTHS = (2 ** 50, 2 ** 63 - 1, 2 ** 32 + 7, 1 << 30)
HOSTILE_ENTRIES = ("../outside.parquet", "/etc/passwd", "lnk/../../outside.parquet", "data/../../x",
                   "data\\..\\x", "C:/x", "", ".", "data/", "data/./a.parquet", "\x00", "~/x")
BAD_NUMBERS = ("nan", "inf", "-inf", "1e400", "", "abc", "0x10", "-0", "1e-400", "9" * 400, " 1 ", "1,5")


class Hang(Exception):
    pass


@dataclass
class Tally:
    cases: int = 0
    results: int = 0
    refused: int = 0
    tracebacks: int = 0
    hangs: int = 0
    failures: list = field(default_factory=list)  # the first few, with what reproduces them
    # results: cases that ended without a bug; refused: those of them where some step gave a PhyPushError

    def to_dict(self) -> dict:
        return {"cases": self.cases, "results": self.results, "refused": self.refused,
                "tracebacks": self.tracebacks, "hangs": self.hangs, "failures": self.failures[:20]}


# -- good inputs ---------------------------------------------------------------------------
def make_seeds(root: Path) -> dict[str, Path]:
    from franka_layout import make_folder

    from phypush_data.convert import convert, synthetic

    recording = synthetic.write_recording(root / "good.mcap", range(6), seed=1)
    dataset = root / "good_ds"
    convert([recording], dataset, workers=1)
    synthetic.write_recording(root / "more" / "more.mcap", range(6, 9), seed=1)  # to append and merge
    csv_root = root / "csv"
    csv_folder, _ = make_folder(csv_root, runs=2)
    return {"recording": recording, "dataset": dataset, "csv": csv_folder}


# -- mutations -------------------------------------------------------------------------------
def mutate_bytes(data: bytes, rng: random.Random) -> tuple[bytes, str]:
    b = bytearray(data)
    kind = rng.choice(("flip", "flips", "truncate", "zero", "insert", "huge", "magic_only", "dup"))
    if kind == "flip":
        i = rng.randrange(len(b))
        b[i] ^= rng.randrange(1, 256)
        return bytes(b), f"flip@{i}"
    if kind == "flips":
        for _ in range(rng.randint(2, 16)):
            b[rng.randrange(len(b))] ^= rng.randrange(1, 256)
        return bytes(b), "flips"
    if kind == "truncate":
        n = rng.randrange(len(b))
        return bytes(b[:n]), f"truncate@{n}"
    if kind == "zero":
        i = rng.randrange(len(b))
        n = rng.randint(1, 256)
        b[i:i + n] = bytes(len(b[i:i + n]))
        return bytes(b), f"zero@{i}+{n}"
    if kind == "insert":
        i = rng.randrange(len(b))
        return bytes(b[:i]) + rng.randbytes(rng.randint(1, 64)) + bytes(b[i:]), f"insert@{i}"
    if kind == "huge":
        i = rng.randrange(max(1, len(b) - 8))
        b[i:i + 8] = rng.choice(HUGE_LENGTHS).to_bytes(8, "little")
        return bytes(b), f"huge@{i}"
    if kind == "magic_only":
        return bytes(b[:8]), "magic_only"
    i, j = sorted(rng.randrange(len(b)) for _ in range(2))
    return bytes(b[:j]) + bytes(b[i:j]) + bytes(b[j:]), f"dup@{i}:{j}"


def _recording_case(good: Path, work: Path, rng: random.Random, note: dict) -> None:
    from phypush_data.recording import read_recording
    from phypush_data.recording.doctor import recover
    from phypush_data.recording.inspect import describe_recording

    data, note["mutation"] = mutate_bytes(good.read_bytes(), rng)
    path = work / "case.mcap"
    path.write_bytes(data)
    for step in (lambda: read_recording(path), lambda: describe_recording(path),
                 lambda: recover(path, work / "recovered.mcap", overwrite=True)):
        try:
            step()
        except PhyPushError:
            note["refused"] = True


def _json_paths(obj, prefix=()):
    """Every (path, value) leaf of a JSON document."""
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from _json_paths(v, prefix + (k,))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from _json_paths(v, prefix + (i,))
    yield prefix, obj


def _set(doc, path, value):
    for key in path[:-1]:
        doc = doc[key]
    doc[path[-1]] = value


def _mutate_dataset(root: Path, rng: random.Random) -> str:
    info_path = root / "meta" / "info.json"
    kind = rng.choice(("info_value", "info_value", "info_entry", "info_drop", "file_bytes", "symlink",
                       "stray", "delete", "info_bytes"))
    if kind in ("info_value", "info_entry", "info_drop"):
        doc = json.loads(info_path.read_text())
        leaves = [(p, v) for p, v in _json_paths(doc) if p]
        if kind == "info_entry":
            leaves = [(p, v) for p, v in leaves if isinstance(v, str) and v.endswith(".parquet")] or leaves
        path, _ = rng.choice(leaves)
        if kind == "info_drop":
            parent = doc
            for key in path[:-1]:
                parent = parent[key]
            del parent[path[-1]]
        else:
            value = rng.choice((*HOSTILE_ENTRIES, -1, 0, 2 ** 62, 1e308, None, True, [], {}, "banana", "2.0",
                                "99.0.0"))
            _set(doc, path, value)
        info_path.write_text(json.dumps(doc))
        return f"{kind}:{'/'.join(map(str, path))}"
    files = sorted(p for p in root.rglob("*") if p.is_file())
    target = rng.choice(files)
    rel = target.relative_to(root)
    if kind in ("file_bytes", "info_bytes"):
        target = info_path if kind == "info_bytes" else target
        data, what = mutate_bytes(target.read_bytes(), rng)
        target.write_bytes(data)
        return f"{kind}:{target.relative_to(root)}:{what}"
    if kind == "symlink":
        outside = root.parent / "outside.parquet"
        shutil.copyfile(target, outside)
        target.unlink()
        target.symlink_to(outside)
        return f"symlink:{rel}"
    if kind == "stray":
        (target.parent / "stray.parquet").write_bytes(target.read_bytes())
        return f"stray:{rel.parent}"
    target.unlink()
    return f"delete:{rel}"


def _dataset_case(good: Path, work: Path, rng: random.Random, note: dict) -> None:
    from phypush_data import merge, open_dataset
    from phypush_data.convert import convert

    root = work / "ds"
    shutil.copytree(good, root)
    note["mutation"] = _mutate_dataset(root, rng)
    # read before verifying, as train/evaluate/merge do: reading alone must fail cleanly too
    for step in (lambda ds: ds.collect(ds.windows()), lambda ds: ds.collect(ds.episodes()),
                 lambda ds: ds.arrays(), lambda ds: ds.verify()):
        try:
            step(open_dataset(root))
        except PhyPushError:
            note["refused"] = True
    if rng.random() < 0.2:  # writers too: append to it, merge it with another dataset
        more = good.parent / "more"
        for step in (lambda: convert([more], root, workers=1),
                     lambda: merge([root, good], work / "merged")):
            try:
                step()
            except PhyPushError:
                note["refused"] = True


def _mutate_text(data: bytes, rng: random.Random) -> tuple[bytes, str]:
    kind = rng.choice(("bytes", "cr_only", "lf_only", "no_final_newline", "drop_line", "dup_line",
                       "bad_number", "empty", "bom"))
    if kind == "bytes":
        return mutate_bytes(data, rng)
    lines = data.split(b"\r\n")
    if kind == "cr_only":
        return data.replace(b"\r\n", b"\r"), kind
    if kind == "lf_only":
        return data.replace(b"\r\n", b"\n"), kind
    if kind == "no_final_newline":
        return data.rstrip(b"\r\n"), kind
    if kind == "empty":
        return b"", kind
    if kind == "bom":
        return b"\xef\xbb\xbf" + data, kind
    i = rng.randrange(len(lines))
    if kind == "drop_line":
        del lines[i]
    elif kind == "dup_line":
        lines.insert(i, lines[i])
    else:
        cells = lines[i].split(b",")
        j = rng.randrange(len(cells))
        cells[j] = rng.choice(BAD_NUMBERS).encode()
        lines[i] = b",".join(cells)
    return b"\r\n".join(lines), f"{kind}@{i}"


def _csv_case(good: Path, work: Path, rng: random.Random, note: dict) -> None:
    from phypush_data.real.franka_csv import import_folder

    folder = work / good.name
    shutil.copytree(good, folder)
    target = rng.choice(sorted(folder.iterdir()))
    data, what = _mutate_text(target.read_bytes(), rng)
    note["mutation"] = f"{target.name}:{what}"
    target.write_bytes(data)
    try:
        import_folder(folder, work / "imported", overwrite=True)
    except PhyPushError:
        pass


CASES: dict[str, Callable[[Path, Path, random.Random, dict], None]] = {
    "recording": _recording_case, "dataset": _dataset_case, "csv": _csv_case}


def _peak_rss_mb() -> float:
    """This process's peak RSS. VmHWM, not ru_maxrss: Linux carries ru_maxrss across exec, so a
    script started from a big process (a pytest worker) would report its parent's peak."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0  # kB
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: KiB


def run(*, cases: int, seconds: float, seed: int, targets: tuple[str, ...], case_timeout_s: float,
        max_rss_mb: float) -> dict:
    tallies = {t: Tally() for t in targets}
    slowest = {"seconds": 0.0, "case": None}
    t0 = time.perf_counter()

    def on_alarm(signum, frame):
        raise Hang()

    signal.signal(signal.SIGALRM, on_alarm)
    with tempfile.TemporaryDirectory(prefix="phypush-fuzz-") as tmp:
        seeds = make_seeds(Path(tmp))
        for i in range(cases):
            if seconds and time.perf_counter() - t0 > seconds:
                break
            target = targets[i % len(targets)]
            tally = tallies[target]
            rng = random.Random(f"{seed}:{i}")
            work = Path(tmp) / f"case-{i}"
            work.mkdir()
            note: dict = {"mutation": "?"}
            start = time.perf_counter()
            signal.setitimer(signal.ITIMER_REAL, case_timeout_s)
            try:
                CASES[target](seeds[target], work, rng, note)
                tally.results += 1
                tally.refused += bool(note.get("refused"))
            except Hang:
                tally.hangs += 1
                tally.failures.append({"case": i, "seed": seed, "kind": "hang", "mutation": note["mutation"]})
            except Exception as exc:  # noqa: BLE001 - the point: anything but PhyPushError is a bug
                tally.tracebacks += 1
                tb = traceback.extract_tb(exc.__traceback__)[-1]
                tally.failures.append({"case": i, "seed": seed, "kind": type(exc).__name__,
                                       "message": str(exc)[:200], "at": f"{tb.filename}:{tb.lineno}",
                                       "mutation": note["mutation"]})
            finally:
                signal.setitimer(signal.ITIMER_REAL, 0)
            elapsed = time.perf_counter() - start
            if elapsed > slowest["seconds"]:
                slowest = {"seconds": round(elapsed, 3), "case": i, "target": target}
            tally.cases += 1
            shutil.rmtree(work, ignore_errors=True)
    peak = _peak_rss_mb()
    total = {k: sum(getattr(t, k) for t in tallies.values()) for k in ("cases", "tracebacks", "hangs")}
    return {
        "cpu_count": os.cpu_count(), "python": platform.python_version(),
        "versions": {p: version(p) for p in ("mcap", "zstandard", "polars", "pyarrow", "numpy")},
        "seed": seed, "seconds": round(time.perf_counter() - t0, 1), **total,
        "peak_rss_mb": round(peak, 1), "rss_ok": peak <= max_rss_mb, "slowest_case": slowest,
        "targets": {t: tally.to_dict() for t, tally in tallies.items()},
        "ok": total["tracebacks"] == 0 and total["hangs"] == 0 and peak <= max_rss_mb,
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--cases", type=int, default=10_000, help="number of cases (default 10000)")
    p.add_argument("--seconds", type=float, default=0.0, help="stop after this long (0: no time budget)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--targets", default=",".join(TARGETS), help="comma-separated: " + ", ".join(TARGETS))
    p.add_argument("--case-timeout", type=float, default=10.0, help="seconds after which a case is a hang")
    p.add_argument("--max-rss-mb", type=float, default=500.0, help="peak RSS allowed (default 500)")
    a = p.parse_args(argv)
    targets = tuple(t for t in a.targets.split(",") if t)
    unknown = set(targets) - set(TARGETS)
    if unknown:
        p.error(f"unknown targets {sorted(unknown)}")
    report = run(cases=a.cases, seconds=a.seconds, seed=a.seed, targets=targets, case_timeout_s=a.case_timeout,
                 max_rss_mb=a.max_rss_mb)
    print(json.dumps(report, indent=2))
    return 0 if report["ok"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
