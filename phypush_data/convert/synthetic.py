"""Analytic stand-in pushes (no MuJoCo) for tests, benchmarks and the golden dataset.

The signals are physically plausible, not simulated: the EE velocity dips after contact by an
amount growing with mass and μ, the object is dragged at the EE speed, friction is μ·m·g while it
slides and F_net = m·a exactly. Labels follow the paper's sampling (m ~ U[0.2, 3] kg,
μ ~ U[0.15, 0.7]); everything is a pure function of (seed, push id).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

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

G_MPS2 = 9.81
DIRECTION = (0.0, 1.0, 0.0)
PERIOD_NS = 10_000_000


def session(source: Source = Source.SIM, lab: str = "synthetic") -> SessionInfo:
    return SessionInfo(robot_model="synthetic_pusher" if source is Source.SIM else "franka_panda",
                       controller="analytic", sample_rate_hz=100.0, source=source, lab=lab,
                       settings={"generator": "phypush_data.convert.synthetic"})


def push(push_id: int, *, seed: int = 0, n_samples: int = 150, contact_index: int = 40,
         mass_kg: float | None = None, mu: float | None = None, source: Source = Source.SIM,
         noise_mps: float = 0.0, v_cmd_mps: float = 0.08, t0_ns: int | None = None):
    """One push: ``(header, ee, truth or None, events)``; truth and CONTACT only for simulation."""
    rng = np.random.default_rng([seed, push_id])
    m = float(rng.uniform(0.2, 3.0)) if mass_kg is None else float(mass_kg)
    f = float(rng.uniform(0.15, 0.7)) if mu is None else float(mu)
    n = n_samples
    t0 = push_id * (n + 100) * PERIOD_NS if t0_ns is None else t0_ns
    t_ns = t0 + np.arange(n, dtype=np.int64) * PERIOD_NS
    k = np.arange(n) - contact_index
    after = np.clip(k, 0, None).astype(np.float64)
    dip = (0.004 + 0.006 * m) * (np.exp(-after / 12.0) - np.exp(-after / 1.5)) * 1.6
    sag = 0.0006 * f * m * (1 - np.exp(-after / 8.0))
    v = np.where(k >= 0, v_cmd_mps - dip - sag, v_cmd_mps)
    v = v + noise_mps * rng.standard_normal(n)
    direction = np.asarray(DIRECTION)
    y = np.cumsum(v) * 0.01
    pos = np.outer(y, direction) + np.array([0.4, 0.0, 0.05])
    quat = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
    zeros = np.zeros((n, 3))
    ee = EndEffectorSamples(t_ns=t_ns, position_m=pos, orientation_xyzw=quat,
                            linear_velocity_mps=np.outer(v, direction), angular_velocity_radps=zeros,
                            cmd_linear_velocity_mps=np.outer(np.full(n, v_cmd_mps), direction),
                            cmd_angular_velocity_radps=zeros)
    truth = None
    events: list[PushEvent] = []
    if source is Source.SIM:
        v_obj = np.where(k >= 0, v - noise_mps * 0.0, 0.0)
        a_obj = np.zeros(n)
        a_obj[1:] = np.diff(v_obj) / 0.01
        moving = v_obj > 1e-3
        f_fric = np.where(moving, f * m * G_MPS2, 0.0)
        f_net = m * a_obj
        f_push = f_net + f_fric
        obj_pos = np.outer(np.cumsum(v_obj) * 0.01, direction) + np.array([0.5, 0.0, 0.075])
        truth = ObjectTruthSamples(
            t_ns=t_ns, position_m=obj_pos, orientation_xyzw=quat, linear_velocity_mps=np.outer(v_obj, direction),
            angular_velocity_radps=zeros, com_acceleration_mps2=np.outer(a_obj, direction),
            push_force_n=np.outer(f_push, direction), friction_force_n=np.outer(-f_fric, direction),
            normal_force_n=np.full(n, m * G_MPS2), net_force_n=np.outer(f_net, direction))
        events.append(PushEvent(int(t_ns[contact_index]), EventKind.CONTACT, sample_index=contact_index))
        labels = Labels(m, MassSource.SIMULATION, f, MuSource.SIMULATION)
    else:
        labels = Labels(m, MassSource.SCALE, f, MuSource.OTHER)
    header = PushHeader(push_id=push_id, object_id="cube_15cm", geometry=ObjectGeometry("box", (0.15, 0.15, 0.15)),
                        surface_id="synthetic_table", commanded_speed_mps=v_cmd_mps, direction=DIRECTION,
                        labels=labels, seed=seed)
    return header, ee, truth, events


def write_recording(path: str | Path, push_ids, *, seed: int = 0, source: Source = Source.SIM,
                    lab: str = "synthetic", overwrite: bool = False, **push_kwargs) -> Path:
    """Write synthetic pushes to an MCAP file with the Recorder."""
    from phypush_data.recording import Recorder

    path = Path(path)
    with Recorder(path, session(source, lab), overwrite=overwrite) as rec:
        for pid in push_ids:
            header, ee, truth, events = push(pid, seed=seed, source=source, **push_kwargs)
            with rec.push(header, t_start_ns=int(ee.t_ns[0])) as w:
                for e in events:
                    w.add_event(e)
                w.add_ee(ee)
                if truth is not None:
                    w.add_truth(truth)
    return path
