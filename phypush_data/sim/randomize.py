"""Apply domain-randomization draws (``phypush_data.robot.randomization``) to one batch of pushes.

Every push keeps its own values inside a single ``mujoco.batch.Batch`` (no recompile):
- model fields, per simulation via ``batch.expand``: joint armature, damping and frictionloss, the
  impedance gains (intvelocity: gainprm[0] = kp, biasprm[1] = −kp, biasprm[2] = −kv), the pad's
  solref time constant, and the cube's size (geom size, its bounding sphere and boxes, the body's
  inertia for its mass; then ``set_const()``, so the derived constants follow). The per-simulation
  model then equals the one MjSpec compiles from the push's profile and cube (tested);
- the start state: each arm starts in steady motion at its own speed and gains, a resized cube
  rests on the table (its centre stays at the profile's, so the near face and the contact move);
- the loop (push.py): per-simulation speed, latency as whole physics steps in the per-step
  control array, measurement filter gains;
- the sensor noise (``add_sensor_noise``): the push's AR(2) model along the push axis, added to
  the measured EE velocity only; the physics and the object's truth never see it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import mujoco.batch
import numpy as np

from phypush_data.robot.profile import RobotProfile
from phypush_data.robot.randomization import Draw
from phypush_data.robot.controller import steady_motion_start
from phypush_data.sim.scene import PUSH_DIRECTION, ContactMode, Scene, SceneKind

# Mean distance from the centre over a square of half-size s is s·(√2 + asinh 1)/3 (scene.py's
# planar yaw friction uses the same geometry).
_YAW_FRICTION_ARM_PER_HALF_SIZE = (math.sqrt(2.0) + math.asinh(1.0)) / 3.0


@dataclass(frozen=True)
class BatchDraws:
    """Per-simulation values of one batch (pushes without a draw take the config's profile)."""

    profiles: tuple[RobotProfile, ...]
    cube_half_m: np.ndarray  # (n,)
    speed_scale: np.ndarray  # (n,)
    delay_steps: np.ndarray  # (n,) int: command latency in physics steps
    filter_alpha: np.ndarray  # (n,) per-step low-pass gain; NaN: no filter
    draws: tuple[Draw | None, ...]
    drawn: frozenset[str]  # the quantities any push of the batch drew (parameter names, cube_edge_m)

    @property
    def any_filter(self) -> bool:
        return bool(np.isfinite(self.filter_alpha).any())


def batch_draws(scene: Scene, profile: RobotProfile, draws: Sequence[Draw | None]) -> BatchDraws:
    profiles = tuple(d.profile if d is not None else profile for d in draws)
    h0 = float(scene.cube_half_size_m[0])
    half = np.array([d.cube_edge_m / 2 if d is not None and d.cube_edge_m is not None else h0 for d in draws])
    h = scene.timestep_s
    tau = np.array([p.get("measurement_filter_s") for p in profiles])
    with np.errstate(divide="ignore"):
        alpha = np.where(tau > 0, -np.expm1(-h / np.where(tau > 0, tau, 1.0)), np.nan)
    return BatchDraws(
        profiles=profiles, cube_half_m=half, speed_scale=np.array([p.get("speed_scale") for p in profiles]),
        delay_steps=np.array([int(round(p.get("command_latency_s") / h)) for p in profiles]),
        filter_alpha=alpha, draws=tuple(draws),
        drawn=frozenset(v[0].split("[")[0] for d in draws if d is not None for v in d.values))


def _vector(profiles: Sequence[RobotProfile], name: str) -> np.ndarray:
    return np.array([p.get(name) for p in profiles])


def apply_model(scene: Scene, batch: mujoco.batch.Batch, bd: BatchDraws, mass_kg: np.ndarray) -> None:
    """Write the randomized model fields (after ``scene.apply_labels``) and recompute the constants.
    Only the fields of drawn quantities become per-simulation (each expand costs memory and time)."""
    randomized = bd.drawn
    dof = scene.robot_dof
    if scene.kind is SceneKind.PANDA:
        model = scene.model
        # actuator a drives joint actuator_trnid[a, 0]: order the actuators like the robot joints
        joint_of_dof = model.dof_jntid[dof]
        act = np.array([int(np.flatnonzero(model.actuator_trnid[:, 0] == j)[0]) for j in joint_of_dof])
        for name, field in (("joint_armature_kgm2", "dof_armature"), ("joint_damping_nms_per_rad", "dof_damping"),
                            ("joint_frictionloss_nm", "dof_frictionloss")):
            if name in randomized:
                batch.expand(field)[:, dof] = _vector(bd.profiles, name)
        if "impedance_kp_nm_per_rad" in randomized:
            kp = _vector(bd.profiles, "impedance_kp_nm_per_rad")
            batch.expand("actuator_gainprm")[:, act, 0] = kp
            batch.expand("actuator_biasprm")[:, act, 1] = -kp
        if "impedance_kd_nms_per_rad" in randomized:
            batch.expand("actuator_biasprm")[:, act, 2] = -_vector(bd.profiles, "impedance_kd_nms_per_rad")
    if "pad_solref_timeconst_s" in randomized:
        batch.expand("geom_solref")[:, scene.pusher_geom, 0] = _vector(bd.profiles, "pad_solref_timeconst_s")
    if "cube_contact_solref_timeconst_s" in randomized:
        batch.expand("geom_solref")[:, scene.cube_geom, 0] = _vector(bd.profiles, "cube_contact_solref_timeconst_s")
    if "cube_edge_m" in randomized:
        _resize_cube(scene, batch, bd.cube_half_m, np.asarray(mass_kg, dtype=np.float64))
    batch.set_const()


def _resize_cube(scene: Scene, batch: mujoco.batch.Batch, half_m: np.ndarray, mass_kg: np.ndarray) -> None:
    """A cube of half-edge ``half_m``: what MjSpec would compile for it, and the labels' mass."""
    g, b = scene.cube_geom, scene.cube_body
    h0 = float(scene.cube_half_size_m[0])
    batch.expand("geom_size")[:, g] = half_m[:, None]
    batch.expand("geom_aabb")[:, g, 3:] = half_m[:, None]  # centred on the geom: only the half-sizes
    batch.expand("geom_rbound")[:, g] = np.sqrt(half_m * half_m + half_m * half_m + half_m * half_m)
    bvh = int(scene.model.body_bvhadr[b])
    batch.expand("bvh_aabb")[:, bvh, 3:] = half_m[:, None]
    edges = np.repeat(2 * half_m[:, None], 3, axis=1)
    # uniform solid box, as scene.apply_labels writes it for the MJCF's cube (same arithmetic, so a
    # drawn edge equal to the MJCF's gives the same bits)
    sq = edges ** 2
    batch.expand("body_inertia")[:, b] = mass_kg[:, None] / 12.0 * (np.sum(sq, axis=1, keepdims=True) - sq)
    if scene.mode is ContactMode.PLANAR:
        # no table contact: seat the body on the table, and scale the yaw friction's lever arm
        body_pos = batch.expand("body_pos")
        body_pos[:, b, 2] = scene.model.body_pos[b, 2] + (half_m - h0)
        loss = batch.expand("dof_frictionloss")
        # yaw: μ m g times the mean lever arm of the base square, written as scene.apply_labels
        # writes it (the slide joints hold μ m g), so the bits match a cube compiled at that size
        loss[:, scene.cube_dof + 2] = loss[:, scene.cube_dof] * half_m * _YAW_FRICTION_ARM_PER_HALF_SIZE


def set_start_state(scene: Scene, batch: mujoco.batch.Batch, bd: BatchDraws, v_push_mps: np.ndarray,
                    damping_m: float) -> None:
    """After ``scene.set_initial_state``: per-simulation steady motion and cube height."""
    qpos, qvel = batch.bind("qpos"), batch.bind("qvel")
    if scene.kind is SceneKind.SLIDER:
        qvel[:, scene.robot_dof[0]] = v_push_mps
    else:
        _, _, jac = scene.kinematics.pose_and_jacobian(scene.q_start_rad)
        act = batch.bind("act")
        for i, p in enumerate(bd.profiles):  # one 7-joint solve per push: independent of the batch
            twist = np.concatenate([v_push_mps[i] * PUSH_DIRECTION, np.zeros(3)])
            qd0, q_set = steady_motion_start(
                scene.q_start_rad, jac, twist, kp=p.get("impedance_kp_nm_per_rad"),
                kv=p.get("impedance_kd_nms_per_rad"), damping=p.get("joint_damping_nms_per_rad"),
                frictionloss=p.get("joint_frictionloss_nm"), damping_m=damping_m)
            qvel[i, scene.robot_dof] = qd0
            act[i] = q_set
    if scene.mode is ContactMode.CONTACT:
        qpos[:, scene.cube_qpos + 2] += bd.cube_half_m - float(scene.cube_half_size_m[0])
    batch.forward()


def delayed_control(sent: np.ndarray, k: int, delay_steps: np.ndarray, substeps: int) -> np.ndarray:
    """(n, substeps, nu) control of period ``k``: physics step k·substeps + s applies the command
    of sample k − ceil((d − s) / substeps), i.e. the one computed d steps earlier (the commands
    before the first are the first: the arm starts in steady motion under it)."""
    n = sent.shape[1]
    s = np.arange(substeps)
    idx = k - (delay_steps[:, None] - s[None, :] + substeps - 1) // substeps
    return sent[np.maximum(idx, 0), np.arange(n)[:, None]]


def ar2_noise(rng: np.random.Generator, n: int, sigma: float, phi1: float, phi2: float) -> np.ndarray:
    """``n`` samples of a stationary AR(2) process e_t = φ1 e_{t−1} + φ2 e_{t−2} + w_t whose
    marginal std is ``sigma``; it starts in its stationary distribution (no warm-up transient)."""
    rho1 = phi1 / (1.0 - phi2)
    rho2 = phi1 * rho1 + phi2
    # innovation variance of a process of unit variance: 1 − φ1 ρ1 − φ2 ρ2
    w_std = math.sqrt(max(0.0, 1.0 - phi1 * rho1 - phi2 * rho2))
    z = rng.standard_normal(max(n, 2))
    e = np.empty(max(n, 2))
    e[0] = z[0]
    e[1] = rho1 * z[0] + math.sqrt(max(0.0, 1.0 - rho1 * rho1)) * z[1]  # corr(e0, e1) = ρ1
    for t in range(2, n):
        e[t] = phi1 * e[t - 1] + phi2 * e[t - 2] + w_std * z[t]
    return sigma * e[:n]


def add_sensor_noise(ee_twist: np.ndarray, bd: BatchDraws) -> None:
    """Add each push's AR(2) noise to its measured EE velocity along the push axis, in place."""
    axis = np.concatenate([PUSH_DIRECTION, np.zeros(3)])
    for i, d in enumerate(bd.draws):
        if d is None or d.noise_entropy is None:
            continue
        p = d.profile
        rng = np.random.default_rng(np.random.SeedSequence(list(d.noise_entropy)))
        noise = ar2_noise(rng, ee_twist.shape[1], p.get("noise_sigma_mps"), p.get("noise_ar1"), p.get("noise_ar2"))
        ee_twist[i] += noise[:, None] * axis
