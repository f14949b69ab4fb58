"""Benchmark: LeRobot v3 export speed next to convert, in pushes/s (and croissant.json's share of convert).

Prints one JSON object: machine (os.cpu_count(), versions), convert pushes/s, export pushes/s and
frames/s, the ratio export/convert, the extrapolated export time for the paper's 31,759 pushes,
and the time mlcroissant needs to load croissant.json (when installed).

    .venv/bin/python benchmarks/export.py                     # 2,000 synthetic 1.5 s pushes
    .venv/bin/python benchmarks/export.py --pushes 31759      # the paper's count
    .venv/bin/python benchmarks/export.py --dataset full_ds   # an existing dataset (no convert timing)

Synthetic pushes (phypush_data.convert.synthetic) have the simulator's channels and sizes (150
samples of EE state and object truth per push, 100 Hz) without needing MuJoCo.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

PAPER_PUSHES = 31_759


def _write_shard(args) -> str:
    path, start, count = args
    from phypush_data.convert import synthetic

    synthetic.write_recording(path, range(start, start + count), seed=42, overwrite=True)
    return path


def _versions() -> dict[str, str]:
    from importlib import metadata

    out = {"python": platform.python_version()}
    for name in ("phypush", "polars", "pyarrow", "datasets", "lerobot-doctor", "mlcroissant"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--pushes", type=int, default=2000)
    p.add_argument("--per-shard", type=int, default=256)
    p.add_argument("--dataset", type=Path, help="export this dataset instead of converting synthetic pushes")
    p.add_argument("--keep", type=Path, help="keep the scratch folder here")
    a = p.parse_args(argv)

    from phypush_data import open_dataset
    from phypush_data.convert.build import convert
    from phypush_data.export import export_lerobot
    from phypush_data.export.lerobot import is_unlicensed
    from phypush_data.export.lerobot_layout import CODEBASE_VERSION, LEROBOT_VERSION

    scratch = Path(tempfile.mkdtemp(prefix="phypush-export-bench-", dir=a.keep))
    result: dict = {"machine": {"cpu_count": os.cpu_count(), "platform": platform.platform(), **_versions()},
                    "lerobot": {"codebase_version": CODEBASE_VERSION, "layout_of": LEROBOT_VERSION}}
    try:
        if a.dataset is None:
            jobs = [(str(scratch / "rec" / f"shard-{k:05d}.mcap"), s, min(a.per_shard, a.pushes - s))
                    for k, s in enumerate(range(0, a.pushes, a.per_shard))]
            (scratch / "rec").mkdir()
            with ProcessPoolExecutor(os.cpu_count() or 1) as pool:
                list(pool.map(_write_shard, jobs))
            t0 = time.perf_counter()
            convert([scratch / "rec"], scratch / "ds", license="CC0-1.0")
            convert_s = time.perf_counter() - t0
            dataset = scratch / "ds"
            result["convert"] = {"pushes": a.pushes, "seconds": round(convert_s, 3),
                                 "pushes_per_s": round(a.pushes / convert_s, 1)}
        else:
            dataset = a.dataset
        ds = open_dataset(dataset)
        pushes = int(ds.info["counts"]["episodes"])
        t0 = time.perf_counter()
        # an unlicensed benchmark dataset is exported as CC0 (it is thrown away afterwards)
        report = export_lerobot(dataset, scratch / "lerobot",
                                license="CC0-1.0" if is_unlicensed(ds.info.get("license")) else None)
        export_s = time.perf_counter() - t0
        result["export_lerobot"] = {"pushes": pushes, "frames": report.frames, "seconds": round(export_s, 3),
                                    "pushes_per_s": round(pushes / export_s, 1),
                                    "frames_per_s": round(report.frames / export_s),
                                    "data_files": len(report.data_files),
                                    "paper_projection_s": round(PAPER_PUSHES * export_s / pushes, 1)}
        if "convert" in result:
            result["export_over_convert"] = round(export_s / result["convert"]["seconds"], 2)
        if (Path(dataset) / "croissant.json").is_file():
            try:
                import mlcroissant as mlc

                t0 = time.perf_counter()
                mlc.Dataset(jsonld=str(Path(dataset) / "croissant.json"))
                result["croissant_validate_s"] = round(time.perf_counter() - t0, 3)
            except ImportError:
                pass
    finally:
        if a.keep is None:
            shutil.rmtree(scratch, ignore_errors=True)
    json.dump(result, sys.stdout, indent=2)
    print()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
