"""Simulation throughput: pushes/s per scene and contact mode against raw mj_step; prints JSON.

    python benchmarks/sim_throughput.py [--pushes 512] [--workers 0] [--scenes panda slider]

For each scene and contact mode, on ``--workers`` threads (0: all cores):
- ``sim_pushes_per_s``: ``simulate_pushes`` (physics, 100 Hz controller, bin averaging, records);
- ``end_to_end_pushes_per_s``: ``generate`` into a temporary folder (the above plus MCAP shards);
- ``raw_steps_per_s``: one ``Batch.step`` call over the same compiled model, the same per-push
  masses and frictions and the same start state, for as many physics steps as the pushes take;
- ``overhead_pct``: how much longer the pushes take than that raw stepping, and its inverse
  ``raw_over_push`` (1 = no overhead);
- ``full_dataset_minutes``: 31,759 pushes at the end-to-end rate.
Each rate also comes per CPU-second (process CPU time of all threads), which a machine shared with
other work does not distort: ``..._per_cpu_s`` × the core count is what free cores would give at
perfect scaling. The load average at the start says how shared the machine was.
Targets (issue 3): the full Panda dataset in <= 5 min on 2 cores (stretch 2.5), overhead <= 25 %.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from importlib.metadata import version

import numpy as np

from phypush_data.sim.generate import GenerateConfig, generate
from phypush_data.sim.push import SAMPLE_PERIOD_S, PushConfig, sample_push_params, simulate_pushes
from phypush_data.sim.scene import ContactMode, SceneKind, load_scene

FULL_DATASET_PUSHES = 31_759


def raw_step_rate(config: PushConfig, params, workers: int) -> tuple[float, int]:
    """(steps/s, steps per push) of plain stepping of the same model and start state."""
    scene = load_scene(config.scene, config.contact)
    steps = config.n_samples * int(round(SAMPLE_PERIOD_S / scene.timestep_s))
    batch = scene.new_batch(len(params), workers)
    scene.apply_labels(batch, np.array([p.mass_kg for p in params]), np.array([p.mu for p in params]),
                       config.pusher_mu)
    scene.set_initial_state(batch, config.speed_mps, np.array([p.cube_offset_m for p in params]),
                            config.gains.damping_m)
    # hold the start's joint speeds as the command (open loop), so the pusher moves on and meets
    # the cube as in a push: the same contacts get solved
    batch.bind("ctrl")[:] = batch.bind("qvel")[:, scene.robot_dof]
    t0 = time.perf_counter()
    batch.step(nstep=steps)
    return len(params) * steps / (time.perf_counter() - t0), steps


def bench_mode(scene: SceneKind, contact: ContactMode, n_pushes: int, workers: int, seed: int) -> dict:
    config = PushConfig(scene=scene, contact=contact)
    params = [sample_push_params(config, seed, i) for i in range(n_pushes)]
    simulate_pushes(config, params[:2], nthread=workers)  # compile and warm up
    t0, c0 = time.perf_counter(), time.process_time()
    pushes = simulate_pushes(config, params, seed=seed, nthread=workers)
    sim_s, sim_cpu = time.perf_counter() - t0, time.process_time() - c0
    c0 = time.process_time()
    raw_steps_per_s, steps = raw_step_rate(config, params, workers)
    raw_cpu = time.process_time() - c0
    with tempfile.TemporaryDirectory() as out:
        gen = GenerateConfig(push=config, n_pushes=n_pushes, seed=seed)
        t0, c0 = time.perf_counter(), time.process_time()
        summary = generate(out, gen, workers=workers)
        e2e_s, e2e_cpu = time.perf_counter() - t0, time.process_time() - c0
        bytes_total = sum(f.stat().st_size for f in os.scandir(out) if f.is_file())
    raw_push_s = n_pushes * steps / raw_steps_per_s
    return {
        "scene": scene.value, "contact": contact.value, "pushes": n_pushes, "samples_per_push": config.n_samples,
        "physics_steps_per_push": steps, "timestep_s": load_scene(scene, contact).timestep_s,
        "sim_pushes_per_s": n_pushes / sim_s, "end_to_end_pushes_per_s": n_pushes / e2e_s,
        "raw_steps_per_s": raw_steps_per_s, "raw_pushes_per_s": n_pushes / raw_push_s,
        "overhead_pct": 100 * (sim_s / raw_push_s - 1), "end_to_end_overhead_pct": 100 * (e2e_s / raw_push_s - 1),
        "raw_over_push": raw_push_s / sim_s,
        "full_dataset_minutes": FULL_DATASET_PUSHES / (n_pushes / e2e_s) / 60,
        "sim_pushes_per_cpu_s": n_pushes / sim_cpu, "end_to_end_pushes_per_cpu_s": n_pushes / e2e_cpu,
        "raw_steps_per_cpu_s": n_pushes * steps / raw_cpu,
        "overhead_pct_cpu": 100 * (sim_cpu / raw_cpu - 1), "end_to_end_overhead_pct_cpu": 100 * (e2e_cpu / raw_cpu - 1),
        "full_dataset_minutes_on_2_free_cores": FULL_DATASET_PUSHES / (2 * n_pushes / e2e_cpu) / 60,
        "failed": sum(not p.ok for p in pushes), "failures": summary.failures,
        "bytes_per_push": bytes_total / n_pushes,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--pushes", type=int, default=512)
    parser.add_argument("--workers", type=int, default=0, help="threads (0: all cores)")
    parser.add_argument("--scenes", nargs="+", default=["panda", "slider"], choices=["panda", "slider"])
    parser.add_argument("--contacts", nargs="+", default=["contact", "planar"], choices=["contact", "planar"])
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    workers = args.workers or (os.cpu_count() or 1)
    load = os.getloadavg() if hasattr(os, "getloadavg") else None
    results = [bench_mode(SceneKind(s), ContactMode(c), args.pushes, workers, args.seed)
               for s in args.scenes for c in args.contacts]
    try:
        affinity = len(os.sched_getaffinity(0))
    except AttributeError:
        affinity = None
    print(json.dumps({
        "benchmark": "sim_throughput", "cpu_count": os.cpu_count(), "usable_cpus": affinity, "workers": workers,
        "load_average_at_start": load,
        "versions": {"python": platform.python_version(), "mujoco": version("mujoco"), "numpy": np.__version__},
        "targets": {"full_panda_dataset_minutes_on_2_cores": 5.0, "stretch_minutes": 2.5, "overhead_pct": 25.0},
        "results": results,
    }, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
