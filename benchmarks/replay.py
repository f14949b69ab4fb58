"""Replay cost: time and peak memory of `replay` for 100 and 1,000 pushes; print JSON.

    python benchmarks/replay.py [--pushes 100 1000] [--no-dataset]

Builds one recording of N simulated Panda pushes (25 distinct pushes from the MuJoCo simulator,
repeated with new ids and times; the analytic stand-in pushes, without an arm, if the simulator
is unavailable), converts it to a dataset, and replays each input into a .rrd. Every step runs in
its own child process started by this small parent: Linux keeps ``ru_maxrss`` across fork + exec,
so a child of a big process would report the parent's peak. Peak RSS is ``resource.getrusage``
in the replaying child (and VmHWM from /proc as a cross-check). Bounded memory shows as a peak
RSS that does not grow with N (pushes stream through ``iter_pushes`` / dataset batches).
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from importlib.metadata import version
from pathlib import Path

# The parent imports nothing heavy (see the docstring); the steps import inside their functions.

TEMPLATES = 25


def _templates():
    """(header, ee, truth, events, failure) of distinct pushes, and where they came from."""
    try:
        from phypush_data.sim.push import PushConfig, sample_push_params, simulate_pushes

        config = PushConfig()
        params = [sample_push_params(config, 0, i) for i in range(TEMPLATES)]
        sims = simulate_pushes(config, params, seed=0)
        return [(s.header, s.ee, s.truth, s.events, s.failure_reason) for s in sims], "mujoco_panda"
    except Exception:  # noqa: BLE001 - the simulator is optional here; say which data was used
        from phypush_data.convert import synthetic

        pushes = [synthetic.push(i, seed=0) for i in range(TEMPLATES)]
        return [(h, ee, tr, ev, "") for h, ee, tr, ev in pushes], "analytic_no_arm"


def _shift(samples, dt_ns: int):
    return replace(samples, t_ns=samples.t_ns + dt_ns) if samples is not None else None


def write_recording(path: Path, n_pushes: int) -> tuple[int, str]:
    from phypush_data.recording import Recorder
    from phypush_data.records import PushEvent, SessionInfo, Source

    templates, origin = _templates()
    info = SessionInfo(robot_model="franka_panda", controller="benchmark", sample_rate_hz=100.0, source=Source.SIM)
    spacing_ns = max(int(t[1].t_ns[-1] - t[1].t_ns[0]) for t in templates) + 1_000_000_000
    samples = 0
    with Recorder(path, info, overwrite=True) as rec:
        for k in range(n_pushes):
            header, ee, truth, events, failure = templates[k % len(templates)]
            shift = k * spacing_ns - int(ee.t_ns[0])
            with rec.push(replace(header, push_id=k), t_start_ns=k * spacing_ns) as w:
                for e in events:
                    w.add_event(PushEvent(e.t_ns + shift, e.kind, e.sample_index, e.window_length, e.detail))
                w.add_ee(_shift(ee, shift))
                if truth is not None:
                    w.add_truth(_shift(truth, shift))
                if failure:
                    w.fail(failure)
            samples += len(ee)
    return samples, origin


def child(source: str, out: str) -> None:
    """Runs in a fresh process: replay ``source`` and report time and peak RSS as JSON."""
    from phypush_data.replay.pushes import iter_replay_pushes
    from phypush_data.replay.rerun_view import write_rrd

    before = resource.getrusage(resource.RUSAGE_SELF)
    rss_before_kib = before.ru_maxrss
    start = time.perf_counter()
    stats = write_rrd(iter_replay_pushes(source), out)
    seconds = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_SELF)
    # CPU time (this process, all threads) next to wall time: on a shared, loaded machine the
    # wall time overstates the cost, the CPU time does not
    cpu_s = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
    print(json.dumps({"seconds": round(seconds, 3), "cpu_seconds": round(cpu_s, 3), "pushes": stats.pushes,
                      "samples": stats.samples,
                      "pushes_per_s": round(stats.pushes / seconds, 1), "rrd_mib": round(stats.bytes / 2**20, 1),
                      "with_robot": stats.with_robot,
                      "peak_rss_mib": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
                      "vm_hwm_mib": _vm_hwm_mib(), "rss_after_imports_mib": round(rss_before_kib / 1024, 1)}))


def read_only(source: str) -> None:
    """The same pushes read but not replayed: the reader's share of the replay's peak memory."""
    from phypush_data.replay.pushes import iter_replay_pushes

    start = time.perf_counter()
    n = sum(1 for _ in iter_replay_pushes(source))
    print(json.dumps({"read_only_seconds": round(time.perf_counter() - start, 3), "read_only_pushes": n,
                      "read_only_peak_rss_mib": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1)}))


def _vm_hwm_mib() -> float | None:
    try:
        line = next(x for x in Path("/proc/self/status").read_text().splitlines() if x.startswith("VmHWM:"))
    except (OSError, StopIteration):
        return None
    return round(int(line.split()[1]) / 1024, 1)


def _step(*argv: str, cwd: str | None = None) -> dict:
    """Run this script with ``argv`` in a child process; its last stdout line is JSON."""
    env = dict(os.environ, RERUN_ANALYTICS="0")
    result = subprocess.run([sys.executable, str(Path(__file__).resolve()), *argv], capture_output=True, text=True,
                            env=env, cwd=cwd)
    if result.returncode != 0:
        raise SystemExit(f"benchmark step {argv} failed:\n{result.stderr}")
    return json.loads(result.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--pushes", type=int, nargs="+", default=[100, 1000])
    parser.add_argument("--no-dataset", action="store_true", help="skip the dataset input")
    parser.add_argument("--child", nargs=2, help=argparse.SUPPRESS)
    parser.add_argument("--make", nargs=2, help=argparse.SUPPRESS)
    parser.add_argument("--read", help=argparse.SUPPRESS)
    parser.add_argument("--convert", nargs=2, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        return child(*args.child)
    if args.read:
        return read_only(args.read)
    if args.make:
        samples, origin = write_recording(Path(args.make[1]), int(args.make[0]))
        return print(json.dumps({"samples": samples, "origin": origin}))
    if args.convert:
        from phypush_data.convert import convert

        convert([args.convert[0]], args.convert[1])
        return print("{}")
    cases = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in args.pushes:
            rec = Path(tmp) / f"pushes-{n}.mcap"
            origin = _step("--make", str(n), str(rec), cwd=tmp)["origin"]  # MuJoCo logs into the cwd
            cases.append({"input": "recording", "origin": origin, "mcap_mib": round(rec.stat().st_size / 2**20, 1),
                          **_step("--child", str(rec), f"{tmp}/rec-{n}.rrd"), **_step("--read", str(rec))})
            if not args.no_dataset:
                ds = Path(tmp) / f"dataset-{n}"
                _step("--convert", str(rec), str(ds))
                cases.append({"input": "dataset", "origin": origin, **_step("--child", str(ds), f"{tmp}/ds-{n}.rrd"),
                              **_step("--read", str(ds))})
    print(json.dumps({
        "benchmark": "replay", "cases": cases, "cpu_count": os.cpu_count(), "python": platform.python_version(),
        "platform": platform.platform(),
        "parent_peak_rss_mib": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
        "versions": {p: version(p) for p in ("rerun-sdk", "numpy", "mcap", "polars", "mujoco")},
    }, indent=2))


if __name__ == "__main__":
    main()
