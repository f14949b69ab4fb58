"""Latency of ``LoggingSession.log()`` seen by a control loop; print JSON.

    python benchmarks/logging_latency.py [--pushes 2] [--samples 700] [--no-sim]

Scenarios (each writes a real recording to a temporary folder):
- ``paced_100hz``: a loop sleeping to 100 Hz (the real robot's rate) logs joint positions and
  velocities; the session computes the EE twist with the Panda model in its writer thread.
- ``unpaced``: the same samples as fast as possible (the hot path's own cost, queue pressure).
- ``sim_robot``: the simulated Panda (``SimRobot`` + ``run_push``), MuJoCo stepping in the loop.

Every log() call is timed with perf_counter_ns. Next to it the loop times a ``baseline``: copying
the same arrays into a list, the least any logger must do, so the machine's own scheduling noise
(other processes, a 2-core VM) can be told apart from the session's overhead. Worst case, p99,
p99.9, median and mean are in microseconds; ``end_push_ms_max`` is the wait at the end of a push.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
import warnings
from importlib.metadata import version
from pathlib import Path

import numpy as np

from phypush_data.real.session import LoggingSession
from phypush_data.records import SessionInfo, Source
from phypush_data.robot.kinematics import panda_kinematics

Q_PUSH_START_RAD = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785])


def _stats(ns: list[int]) -> dict:
    us = np.asarray(ns, dtype=np.float64) / 1e3
    return {"calls": int(us.size), "worst_us": round(float(us.max()), 1),
            "p999_us": round(float(np.percentile(us, 99.9)), 1), "p99_us": round(float(np.percentile(us, 99)), 1),
            "p50_us": round(float(np.median(us)), 1), "mean_us": round(float(us.mean()), 1)}


def _synthetic(folder: Path, name: str, pushes: int, samples: int, rate_hz: float | None) -> dict:
    rng = np.random.default_rng(0)
    info = SessionInfo(robot_model="franka_panda", controller="benchmark", sample_rate_hz=100.0, source=Source.REAL)
    log_ns, base_ns, end_ms, keep = [], [], [], []
    with LoggingSession(folder / f"{name}.mcap", info, kinematics=panda_kinematics()) as session:
        t_ns = 0
        for _ in range(pushes):
            session.start_push("cube15", "wood", mass_kg=0.5, mu=0.34)
            next_tick = time.perf_counter()
            for i in range(samples):
                if rate_hz:
                    next_tick += 1.0 / rate_hz
                    time.sleep(max(0.0, next_tick - time.perf_counter()))
                q = Q_PUSH_START_RAD + 0.0004 * i + 1e-5 * rng.standard_normal(7)
                dq = 0.04 + 1e-3 * rng.standard_normal(7)
                cmd = (0.0, 0.08, 0.0)
                a = time.perf_counter_ns()
                keep.append((t_ns, np.array(q), np.array(dq), np.array(cmd)))
                b = time.perf_counter_ns()
                session.log(t_ns, joint_position_rad=q, joint_velocity_radps=dq, cmd_linear_velocity_mps=cmd)
                c = time.perf_counter_ns()
                base_ns.append(b - a)
                log_ns.append(c - b)
                t_ns += 10_000_000
            keep.clear()
            start = time.perf_counter()
            session.end_push()
            end_ms.append((time.perf_counter() - start) * 1e3)
            t_ns += 1_000_000_000
        dropped = session.stats.n_dropped
    return {"log": _stats(log_ns), "baseline_copy": _stats(base_ns), "dropped": dropped,
            "end_push_ms_max": round(max(end_ms), 2)}


def _sim(folder: Path, pushes: int) -> dict:
    from phypush_data.real.backends import SimRobot, run_push

    robot = SimRobot()
    timings: list[int] = []
    with LoggingSession(folder / "sim.mcap", robot.session_info(), kinematics=robot.kinematics) as session:
        original = session.log

        def timed_log(*args, **kwargs):  # the same call run_push makes, timed from outside
            a = time.perf_counter_ns()
            original(*args, **kwargs)
            timings.append(time.perf_counter_ns() - a)

        session.log = timed_log
        start = time.perf_counter()
        for k in range(pushes):
            run_push(session, robot, object_id="cube15", surface_id="wood", mass_kg=0.5 + 0.5 * k, mu=0.34)
        seconds = time.perf_counter() - start
        dropped = session.stats.n_dropped
    return {"log": _stats(timings), "dropped": dropped, "seconds_per_7s_push": round(seconds / pushes, 2)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--pushes", type=int, default=2)
    parser.add_argument("--samples", type=int, default=700, help="samples per push")
    parser.add_argument("--no-sim", action="store_true", help="skip the MuJoCo scenario")
    args = parser.parse_args()
    warnings.simplefilter("ignore")  # the synthetic states trip no guard, but never print mid-run
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        result = {"paced_100hz": _synthetic(folder, "paced", args.pushes, args.samples, 100.0),
                  "unpaced": _synthetic(folder, "unpaced", args.pushes, args.samples, None)}
        if not args.no_sim:
            result["sim_robot"] = _sim(folder, args.pushes)
    result["machine"] = {"cpu_count": os.cpu_count(), "load_average_1m": round(os.getloadavg()[0], 2),
                         "python": platform.python_version(), "platform": platform.platform(),
                         "numpy": version("numpy"), "mcap": version("mcap"), "mujoco": version("mujoco"),
                         "phypush": version("phypush")}
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
