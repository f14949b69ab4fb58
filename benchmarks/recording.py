"""Recording throughput: write and read >= 100k end-effector samples; print JSON.

    python benchmarks/recording.py [--samples 100000] [--push-samples 700] [--repeats 5]

Reports samples/s written (with and without /tf viewer transforms) and read, bytes per sample,
medians over repeats, the core count and library versions. Targets (issue 2): write >= 200k
samples/s on one core (< 20 % on top of a 100 Hz simulation loop), read >= 1M samples/s.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import tempfile
import time
from importlib.metadata import version
from pathlib import Path

import numpy as np

from phypush_data.recording import Recorder, read_recording
from phypush_data.records import (EndEffectorSamples, Labels, MassSource, MuSource, ObjectGeometry, PushHeader,
                                  SessionInfo, Source)


def make_push(rng: np.random.Generator, n: int, t0_ns: int) -> EndEffectorSamples:
    t = t0_ns + np.arange(n, dtype=np.int64) * 10_000_000
    quat = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
    return EndEffectorSamples(
        t_ns=t, position_m=rng.normal(size=(n, 3)), orientation_xyzw=quat,
        linear_velocity_mps=rng.normal(size=(n, 3)), angular_velocity_radps=rng.normal(size=(n, 3)),
        cmd_linear_velocity_mps=rng.normal(size=(n, 3)), cmd_angular_velocity_radps=np.zeros((n, 3)),
        joint_position_rad=rng.normal(size=(n, 7)), joint_velocity_radps=rng.normal(size=(n, 7)))


def header(i: int) -> PushHeader:
    return PushHeader(push_id=i, object_id="cube15", geometry=ObjectGeometry("box", (0.15, 0.15, 0.15)),
                      surface_id="table", commanded_speed_mps=0.08, direction=(0.0, 1.0, 0.0),
                      labels=Labels(1.0, MassSource.SIMULATION, 0.3, MuSource.SIMULATION))


def write(path: Path, pushes: list[EndEffectorSamples], tf_stride: int) -> float:
    session = SessionInfo("franka_panda", "bench", 100.0, Source.SIM)
    start = time.perf_counter()
    with Recorder(path, session, overwrite=True, tf_stride=tf_stride) as rec:
        for i, samples in enumerate(pushes):
            with rec.push(header(i), t_start_ns=int(samples.t_ns[0])) as push:
                push.add_ee(samples)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--samples", type=int, default=100_000)
    parser.add_argument("--push-samples", type=int, default=700)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    n_push = max(1, args.samples // args.push_samples)
    pushes = [make_push(rng, args.push_samples, i * (args.push_samples + 100) * 10_000_000) for i in range(n_push)]
    total = n_push * args.push_samples
    results: dict[str, list[float]] = {"write_no_tf": [], "write_tf4": [], "read": [], "read_no_crc": []}
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.mcap"
        for _ in range(args.repeats):
            results["write_no_tf"].append(total / write(path, pushes, tf_stride=0))
            size_no_tf = path.stat().st_size
            results["write_tf4"].append(total / write(path, pushes, tf_stride=4))
            start = time.perf_counter()
            rec = read_recording(path)
            results["read"].append(total / (time.perf_counter() - start))
            assert sum(len(p.ee) for p in rec.pushes) == total
            start = time.perf_counter()
            read_recording(path, check_crcs=False)
            results["read_no_crc"].append(total / (time.perf_counter() - start))
            size_tf = path.stat().st_size
    print(json.dumps({
        "benchmark": "recording", "samples": total, "pushes": n_push, "repeats": args.repeats,
        "write_samples_per_s_median": statistics.median(results["write_no_tf"]),
        "write_with_tf_stride4_samples_per_s_median": statistics.median(results["write_tf4"]),
        "read_samples_per_s_median": statistics.median(results["read"]),
        "read_without_crc_check_samples_per_s_median": statistics.median(results["read_no_crc"]),
        "bytes_per_sample": size_no_tf / total, "bytes_per_sample_with_tf_stride4": size_tf / total,
        "targets": {"write_samples_per_s": 200_000, "read_samples_per_s": 1_000_000},
        "cpu_count": os.cpu_count(), "python": platform.python_version(),
        "versions": {p: version(p) for p in ("mcap", "protobuf", "numpy", "zstandard")},
    }, indent=2))


if __name__ == "__main__":
    main()
