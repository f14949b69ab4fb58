"""From one simulation's raw arrays to the shared records: bin-averaged object signals, EE samples,
the contact event and the failure/quality verdict.

Conventions (records.py): sample j is taken at t_j = t_start + (j + 1)·10 ms; pose and velocity are
the state at t_j; forces and the CoM acceleration are means over the period (t_{j−1}, t_j] of the
physics steps inside it. The mean acceleration over a period is exactly Δv/Δt of the period's
edge velocities (the integrator adds h·a each step), so F_net and m·a agree to round-off whenever
the recorded forces are complete.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from phypush_data.records import (
    EndEffectorSamples,
    EventKind,
    Labels,
    MassSource,
    MuSource,
    NamedValue,
    ObjectGeometry,
    ObjectTruthSamples,
    PushEvent,
    PushHeader,
)
from phypush_data.robot.kinematics import matrix_to_quat_xyzw, quat_wxyz_to_matrix
from phypush_data.sim.scene import PUSH_DIRECTION, ContactMode, Scene


@dataclass(frozen=True)
class SimulatedPush:
    header: PushHeader
    t_start_ns: int
    ee: EndEffectorSamples
    truth: ObjectTruthSamples
    events: tuple[PushEvent, ...]  # CONTACT (the recorder writes PUSH_START and PUSH_END)
    contact_index: int  # first sample whose period saw pusher-cube contact, -1 if none
    failure_reason: str = ""  # "" for a good push
    quality_flags: tuple[str, ...] = ()

    @property
    def ok(self) -> bool:
        return not self.failure_reason


OBJECT_ID = "cube15"
_MAX_CUBE_SPEED_MPS = 1.0  # a cube pushed at 0.08 m/s never gets near this unless it blew up
_MAX_EE_OFF_LINE_M = 0.02  # the controller holds the push line within millimetres


def _cube_state(scene: Scene, qpos: np.ndarray, qvel: np.ndarray, lift_m: float = 0.0):
    """World-frame CoM position, orientation (x, y, z, w), linear and angular velocity."""
    if scene.mode is ContactMode.CONTACT:
        pos, quat_wxyz = qpos[:, :3], qpos[:, 3:7]
        rot = quat_wxyz_to_matrix(quat_wxyz)
        # free joint: linear velocity in the world frame, angular velocity in the body frame
        ang = (rot @ qvel[:, 3:6, None])[..., 0]
        return pos, quat_wxyz[:, [1, 2, 3, 0]] / np.linalg.norm(quat_wxyz, axis=1, keepdims=True), qvel[:, :3], ang, rot
    n = len(qpos)
    # lift_m: a randomized cube's body is seated higher or lower by its half-edge change
    pos = scene.cube_start_m + np.column_stack([qpos[:, 0], qpos[:, 1], np.full(n, lift_m)])
    yaw = qpos[:, 2]
    quat = np.column_stack([np.zeros(n), np.zeros(n), np.sin(yaw / 2), np.cos(yaw / 2)])
    lin = np.column_stack([qvel[:, 0], qvel[:, 1], np.zeros(n)])
    ang = np.column_stack([np.zeros(n), np.zeros(n), qvel[:, 2]])
    return pos, quat, lin, ang, None


def _object_forces(scene: Scene, mass_kg: float, push: np.ndarray, table: np.ndarray, cube_qfrc: np.ndarray):
    """(friction (S,3), normal (S,), net (S,3)) from the period-mean forces on the cube."""
    g = scene.gravity_mps2
    if scene.mode is ContactMode.CONTACT:
        # the table is the plane z = 0: its normal is +z, everything else is tangential
        friction = np.column_stack([table[:, 0], table[:, 1], np.zeros(len(table))])
        normal = table[:, 2]
        net = push + table + np.array([0.0, 0.0, -mass_kg * g])
        return friction, normal, net
    # planar: the slide joints carry the table friction (frictionloss) plus the pusher's force
    friction = np.column_stack([cube_qfrc[:, 0] - push[:, 0], cube_qfrc[:, 1] - push[:, 1], np.zeros(len(push))])
    # The frictionloss is μ·m·g: the planar model's table load is m·g by definition. (The pad's
    # small vertical force goes into the planar constraint, not into the friction law.)
    normal = np.full(len(push), mass_kg * g)
    net = np.column_stack([push[:, 0] + friction[:, 0], push[:, 1] + friction[:, 1], np.zeros(len(push))])
    return friction, normal, net


def _verdict(scene: Scene, config, r, i: int, contact_index: int, cube_rot, cube_lin, window) -> tuple[str, tuple[str, ...]]:
    arrays = (r.q[i], r.qd[i], r.ee_twist[i], r.cube_qpos[i], r.cube_qvel[i], r.push_force[i], r.table_force[i],
              r.cube_qfrc[i])
    off_line = r.ee_p[i] - scene.ee_start_m
    off_line = off_line - (off_line @ PUSH_DIRECTION)[:, None] * PUSH_DIRECTION
    if (r.unstable[i] or not all(np.isfinite(a).all() for a in arrays)
            or np.abs(cube_lin).max() > _MAX_CUBE_SPEED_MPS
            or np.linalg.norm(off_line, axis=1).max() > _MAX_EE_OFF_LINE_M):
        return "unstable", ()
    if contact_index < 0:
        return "no_contact", ()
    if cube_rot is not None:
        tilt_deg = np.degrees(np.arccos(np.clip(cube_rot[:, 2, 2], -1.0, 1.0)))
        if tilt_deg.max() > config.tip_angle_deg:
            return "tipped", ()
    pre, length = window
    if contact_index - pre < 0 or contact_index - pre + length > config.n_samples:
        return "window_truncated", ()
    flags = []
    if not r.touched[i, contact_index:contact_index - pre + length].all():
        flags.append("contact_interrupted")  # the cube ran ahead of the pad for a period
    return "", tuple(flags)


def build_push(scene: Scene, config, params, r, i: int, *, seed: int | None, sample_period_s: float,
               sample_period_ns: int, window: tuple[int, int]):
    """The SimulatedPush of simulation ``i`` of rollout ``r``."""
    n_samples = config.n_samples
    t_start_ns = int(params.push_id) * config.push_spacing_ns
    t_ns = t_start_ns + sample_period_ns * np.arange(1, n_samples + 1, dtype=np.int64)

    draw = getattr(params, "randomized", None)
    edges = scene.cube_edges_m
    if draw is not None and draw.cube_edge_m is not None:
        edges = (float(draw.cube_edge_m),) * 3
    lift_m = (edges[2] - scene.cube_edges_m[2]) / 2 if scene.mode is ContactMode.PLANAR else 0.0
    pos, quat, lin, ang, rot = _cube_state(scene, r.cube_qpos[i], r.cube_qvel[i], lift_m)
    acc = np.diff(lin, axis=0) / sample_period_s  # mean over each period (see module doc)
    friction, normal, net = _object_forces(scene, params.mass_kg, r.push_force[i], r.table_force[i], r.cube_qfrc[i])
    truth = ObjectTruthSamples(
        t_ns=t_ns, position_m=pos[1:], orientation_xyzw=quat[1:], linear_velocity_mps=lin[1:],
        angular_velocity_radps=ang[1:], com_acceleration_mps2=acc, push_force_n=r.push_force[i].copy(),
        friction_force_n=friction, normal_force_n=normal, net_force_n=net)
    ee = EndEffectorSamples(
        t_ns=t_ns, position_m=r.ee_p[i].copy(), orientation_xyzw=matrix_to_quat_xyzw(r.ee_rot[i]),
        linear_velocity_mps=r.ee_twist[i, :, :3].copy(), angular_velocity_radps=r.ee_twist[i, :, 3:].copy(),
        cmd_linear_velocity_mps=r.cmd_twist[i, :, :3].copy(), cmd_angular_velocity_radps=r.cmd_twist[i, :, 3:].copy(),
        joint_position_rad=r.q[i].copy(), joint_velocity_radps=r.qd[i].copy())

    touched = np.flatnonzero(r.touched[i])
    contact_index = int(touched[0]) if len(touched) else -1
    reason, flags = _verdict(scene, config, r, i, contact_index, None if rot is None else rot[1:], lin, window)
    events = ()
    if contact_index >= 0:
        events = (PushEvent(int(t_ns[contact_index]), EventKind.CONTACT, sample_index=contact_index,
                            detail="first sample period with pusher-cube contact"),)
    surface = "sim_table" if scene.mode is ContactMode.CONTACT else "sim_planar"
    header = PushHeader(
        push_id=int(params.push_id), object_id=OBJECT_ID,
        geometry=ObjectGeometry("box", edges), surface_id=surface,
        commanded_speed_mps=float(config.speed_mps), direction=tuple(float(x) for x in PUSH_DIRECTION),
        labels=Labels(float(params.mass_kg), MassSource.SIMULATION, float(params.mu), MuSource.SIMULATION),
        seed=seed, notes=f"scene={scene.kind.value} contact={scene.mode.value} "
                         f"cube_offset_m={params.cube_offset_m:.6g}",
        randomized=() if draw is None else tuple(NamedValue(*v) for v in draw.values))
    return SimulatedPush(header=header, t_start_ns=t_start_ns, ee=ee, truth=truth, events=events,
                         contact_index=contact_index, failure_reason=reason, quality_flags=flags)
