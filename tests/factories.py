"""Small, deterministic records for tests (no simulator needed)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from phypush_data.recording import Recorder
from phypush_data.records import (
    EndEffectorSamples,
    EventKind,
    Labels,
    MassSource,
    MuSource,
    ObjectGeometry,
    ObjectTruthSamples,
    PushEvent,
    PushHeader,
    SessionInfo,
    Source,
)

PERIOD_NS = 10_000_000  # 100 Hz


def session(source: Source = Source.SIM) -> SessionInfo:
    return SessionInfo(robot_model="franka_panda", controller="test", sample_rate_hz=100.0, source=source,
                       lab="tests", settings={"scene": "synthetic"})


def header(push_id: int, mass_kg: float = 1.0, mu: float | None = 0.3) -> PushHeader:
    labels = Labels(mass_kg, MassSource.SIMULATION, mu, MuSource.SIMULATION if mu is not None else MuSource.UNKNOWN)
    return PushHeader(push_id=push_id, object_id="cube15", geometry=ObjectGeometry("box", (0.15, 0.15, 0.15)),
                      surface_id="table", commanded_speed_mps=0.08, direction=(0.0, 1.0, 0.0), labels=labels,
                      seed=1234 + push_id)


def ee_samples(n: int, t0_ns: int = 0, *, rng: np.random.Generator | None = None, joints: int = 7) -> EndEffectorSamples:
    rng = rng or np.random.default_rng(0)
    t = t0_ns + np.arange(n, dtype=np.int64) * PERIOD_NS
    vel = np.zeros((n, 3))
    vel[:, 1] = 0.08 + 0.003 * rng.standard_normal(n)
    return EndEffectorSamples(
        t_ns=t, position_m=np.cumsum(vel, axis=0) * 0.01, orientation_xyzw=np.tile([1.0, 0, 0, 0], (n, 1)),
        linear_velocity_mps=vel, angular_velocity_radps=np.zeros((n, 3)),
        cmd_linear_velocity_mps=np.tile([0.0, 0.08, 0.0], (n, 1)), cmd_angular_velocity_radps=np.zeros((n, 3)),
        joint_position_rad=rng.standard_normal((n, joints)) if joints else None,
        joint_velocity_radps=rng.standard_normal((n, joints)) if joints else None)


def truth_samples(n: int, t0_ns: int = 0, *, rng: np.random.Generator | None = None) -> ObjectTruthSamples:
    rng = rng or np.random.default_rng(1)
    t = t0_ns + np.arange(n, dtype=np.int64) * PERIOD_NS

    def v3():
        return rng.standard_normal((n, 3))

    return ObjectTruthSamples(t_ns=t, position_m=v3(), orientation_xyzw=np.tile([0, 0, 0, 1.0], (n, 1)),
                              linear_velocity_mps=v3(), angular_velocity_radps=v3(), com_acceleration_mps2=v3(),
                              push_force_n=v3(), friction_force_n=v3(), normal_force_n=rng.random(n) * 10,
                              net_force_n=v3())


def write_pushes(path: Path, n_pushes: int, samples_per_push: int = 120, *, truth: bool = True) -> None:
    """A closed recording with ``n_pushes`` complete pushes."""
    with Recorder(path, session()) as rec:
        for k in range(n_pushes):
            t0 = k * (samples_per_push + 100) * PERIOD_NS
            with rec.push(header(k, mass_kg=0.5 + 0.1 * k), t_start_ns=t0) as push:
                push.add_ee(ee_samples(samples_per_push, t0, rng=np.random.default_rng(k)))
                push.add_event(PushEvent(t0 + 40 * PERIOD_NS, EventKind.CONTACT, sample_index=40))
                if truth:
                    push.add_truth(truth_samples(samples_per_push, t0, rng=np.random.default_rng(100 + k)))


def load_benchmark(name: str):
    """The module ``benchmarks/<name>.py`` (the benchmarks are scripts, not a package)."""
    import importlib.util
    import sys

    path = Path(__file__).resolve().parents[1] / "benchmarks" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(f"benchmark_{name}", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module
