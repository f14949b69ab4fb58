"""Physically plausible pushes for replay tests and the README figures (no simulator needed).

The Panda follows a straight push line by differential IK on the simulator's kinematic model, so
its recorded joints reproduce the recorded EE pose (the replay draws links only then). The EE
velocity dips at contact (deeper for heavier objects) and recovers; the object is pushed at the
pad's speed, with Coulomb friction μ m g while it slides and F_net = m a.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from factories import PERIOD_NS
from phypush_data.recording import Recorder
from phypush_data.records import (EndEffectorSamples, EventKind, Labels, MassSource, MuSource, ObjectGeometry,
                                  ObjectTruthSamples, PushEvent, PushHeader, SessionInfo, Source)
from phypush_data.robot.kinematics import PANDA_XML, panda_kinematics, quat_wxyz_to_matrix

G_MPS2 = 9.81
DT_S = PERIOD_NS * 1e-9
V_CMD_MPS = 0.08
READY_Q = np.array([0.0, 0.3, 0.0, -2.0, 0.0, 2.3, 0.785])


def _limits() -> tuple[np.ndarray, np.ndarray]:
    root = ET.parse(PANDA_XML).getroot()
    ranges = [[float(x) for x in j.get("range").split()] for j in root.iter("joint") if j.get("range")]
    lo, hi = np.array(ranges).T
    return lo, hi


def arm_path(n: int, v_mps: np.ndarray, start_m=(0.47, -0.125, 0.035)) -> tuple[np.ndarray, np.ndarray]:
    """Joint positions (n, 7) and speeds moving the EE along +y at v_mps, hand pointing down."""
    kin = panda_kinematics()
    lo, hi = _limits()
    down = quat_wxyz_to_matrix(np.array([0.0, 1.0, 0.0, 0.0]))
    q = kin.inverse(np.asarray(start_m, float), down, READY_Q, lower=lo, upper=hi)
    qs, qds = np.empty((n, 7)), np.empty((n, 7))
    for k in range(n):
        _, _, jac = kin.pose_and_jacobian(q)
        twist = np.array([0.0, v_mps[k], 0.0, 0.0, 0.0, 0.0])
        qd = jac.T @ np.linalg.solve(jac @ jac.T, twist)  # minimum-norm joint speeds (J⁺ v)
        qs[k], qds[k] = q, qd
        q = q + qd * DT_S
    return qs, qds


def velocity_profile(n: int, contact: int, mass_kg: float, mu: float, rng: np.random.Generator,
                     noise_mps: float = 0.0008) -> np.ndarray:
    """EE speed: steady, a dip at contact ∝ mass that recovers in ~0.1 s, a small friction sag."""
    t = (np.arange(n) - contact) * DT_S
    v = np.full(n, V_CMD_MPS * 0.985)
    after = t >= 0
    tau_s = 0.04 + 0.02 * mass_kg
    dip = 0.009 * mass_kg + 0.004
    ta = t[after]
    v[after] -= dip * (ta / tau_s) * np.exp(1 - ta / tau_s) + 0.004 * mu * mass_kg * (1 - np.exp(-ta / 0.2))
    v[after & (t < DT_S)] -= 0.5 * dip  # the impact itself: the most negative acceleration at contact
    return v + noise_mps * rng.standard_normal(n)


def make_push(push_id: int, *, mass_kg: float, mu: float, n: int = 200, contact: int = 60, t0_ns: int = 0,
              sim: bool = True, seed: int = 0):
    rng = np.random.default_rng(seed + push_id)
    v = velocity_profile(n, contact, mass_kg, mu, rng)
    q, qd = arm_path(n, v)
    kin = panda_kinematics()
    p, quat, lin, ang = kin.ee_state(q, qd)
    t = t0_ns + np.arange(n, dtype=np.int64) * PERIOD_NS
    cmd = np.tile([0.0, V_CMD_MPS, 0.0], (n, 1))
    ee = EndEffectorSamples(t_ns=t, position_m=p, orientation_xyzw=quat, linear_velocity_mps=lin,
                            angular_velocity_radps=ang, cmd_linear_velocity_mps=cmd,
                            cmd_angular_velocity_radps=np.zeros((n, 3)), joint_position_rad=q,
                            joint_velocity_radps=qd)
    truth = None
    if sim:
        v_obj = np.where(np.arange(n) >= contact, lin[:, 1], 0.0)
        a_obj = np.concatenate([[0.0], np.diff(v_obj) / DT_S])
        y0 = p[contact, 1] + 0.005 + 0.075
        y = y0 + np.concatenate([[0.0], np.cumsum(v_obj[1:] * DT_S)])
        pos = np.stack([np.full(n, p[0, 0]), y, np.full(n, 0.075)], axis=1)
        sliding = v_obj > 1e-3
        f_fric = np.zeros((n, 3))
        f_fric[:, 1] = -mu * mass_kg * G_MPS2 * sliding
        f_net = np.zeros((n, 3))
        f_net[:, 1] = mass_kg * a_obj
        f_push = f_net - f_fric
        zeros = np.zeros((n, 3))
        vel = zeros.copy()
        vel[:, 1] = v_obj
        acc = zeros.copy()
        acc[:, 1] = a_obj
        truth = ObjectTruthSamples(t_ns=t, position_m=pos, orientation_xyzw=np.tile([0, 0, 0, 1.0], (n, 1)),
                                   linear_velocity_mps=vel, angular_velocity_radps=zeros, com_acceleration_mps2=acc,
                                   push_force_n=f_push, friction_force_n=f_fric,
                                   normal_force_n=np.full(n, mass_kg * G_MPS2), net_force_n=f_net)
    return ee, truth


def header(push_id: int, mass_kg: float, mu: float | None, *, real: bool = False) -> PushHeader:
    if real:
        labels = Labels(mass_kg, MassSource.SCALE, mu, MuSource.INCLINE if mu is not None else MuSource.UNKNOWN)
    else:
        labels = Labels(mass_kg, MassSource.SIMULATION, mu, MuSource.SIMULATION)
    return PushHeader(push_id=push_id, object_id="cube15", geometry=ObjectGeometry("box", (0.15, 0.15, 0.15)),
                      surface_id="rubber" if real else "table", commanded_speed_mps=V_CMD_MPS,
                      direction=(0.0, 1.0, 0.0), labels=labels, seed=None if real else 1000 + push_id)


def write_recording(path: Path, labels: list[tuple[float, float]], *, real: bool = False, n: int = 200,
                    contact: int = 60) -> Path:
    """A closed recording, one push per (mass_kg, mu). Real-style: Source.REAL, no truth channel,
    no CONTACT event (the window is found by the robust rule), μ measured on an incline."""
    info = SessionInfo(robot_model="franka_panda", controller="test_impedance", sample_rate_hz=100.0,
                       source=Source.REAL if real else Source.SIM, lab="tests")
    with Recorder(path, info, overwrite=True) as rec:
        for k, (mass, mu) in enumerate(labels):
            t0 = k * (n + 100) * PERIOD_NS
            ee, truth = make_push(k, mass_kg=mass, mu=mu, n=n, contact=contact, t0_ns=t0, sim=not real)
            with rec.push(header(k, mass, mu, real=real), t_start_ns=t0) as push:
                push.add_ee(ee)
                if not real:
                    push.add_event(PushEvent(t0 + contact * PERIOD_NS, EventKind.CONTACT, sample_index=contact))
                    push.add_truth(truth)
    return path
