"""Compiled push scenes: build the MJCF with a robot profile, resolve every id once, write per-push
parameters.

The geometry, inertias and limits live in ``assets/*.xml``; the robot's fitted physics lives in a
robot profile (``phypush_data.robot``). A scene is the MJCF edited with ``mujoco.MjSpec`` from the
profile, then compiled: joint armature, damping and frictionloss and the impedance gains kp/kv
(Panda only: the slider scene has no arm and ignores those), the gear spring of an elastic joint
(``joint_stiffness_nm_per_rad`` > 0: a second hinge on the joint's axis in the same body, so the
link angle is motor + spring angle, the actuator and the armature stay on the motor hinge, and the
measured angle is the link's), the pusher pad's solref time
constant, the cube-table contact's, and the cube pose with the push start (the Panda's ``push_start`` site, the slider's
carriage) moved with it so the gap to the cube face stays the MJCF's. The profile's loop
parameters (latency, measurement filter, speed scale) are the push loop's business (push.py); its
noise model is applied only by randomization. Scenes are cached per (kind, mode, the profile values
they depend on), so profiles differing only in loop or noise parameters share one compiled model.
This module then writes the per-push mass and friction into a ``mujoco.batch.Batch``.
"""
from __future__ import annotations

import enum
import functools
import math
from dataclasses import dataclass

import mujoco
import mujoco.batch
import numpy as np

from phypush_data.errors import InputError
from phypush_data.robot.profile import PARAMETERS, RobotProfile, default_profile
from phypush_data.robot.controller import steady_motion_start
from phypush_data.robot.kinematics import ASSETS_DIR, PandaKinematics, panda_kinematics

PUSH_DIRECTION = np.array([0.0, 1.0, 0.0])  # base +Y, as on the real robot (facts §2)
# IK seed: Franka's "ready" pose, so the start pose is the elbow-up solution an operator would use.
_READY_POSE_RAD = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])
# Mean distance from the centre over a square of half-size s is s·(√2 + asinh 1)/3: the lever arm
# of uniform Coulomb friction against yaw in the planar mode.
_YAW_FRICTION_ARM_PER_HALF_SIZE = (math.sqrt(2.0) + math.asinh(1.0)) / 3.0


class SceneKind(enum.Enum):
    PANDA = "panda"
    SLIDER = "slider"


class ContactMode(enum.Enum):
    CONTACT = "contact"  # free cube, real cube-table contact
    PLANAR = "planar"  # slide/slide/hinge cube, joint frictionloss = μ·m·g


@dataclass(frozen=True)
class SensorSlice:
    found: int  # sensordata index of the contact count
    force: slice  # sensordata indices of the net force (world frame, on the cube)


@dataclass(frozen=True)
class Scene:
    kind: SceneKind
    mode: ContactMode
    model: mujoco.MjModel
    n_robot_joints: int
    robot_qpos: np.ndarray  # qpos addresses of the robot joints
    robot_dof: np.ndarray  # dof addresses of the robot joints (the motor side of an elastic one)
    # Elastic joints (robot profile joint_stiffness_nm_per_rad > 0): which robot joints, and the
    # qpos / dof addresses of their link-side spring hinges. The measured joint angle is motor + spring.
    elastic_joints: np.ndarray
    elastic_qpos: np.ndarray
    elastic_dof: np.ndarray
    cube_body: int
    cube_geom: int
    pusher_geom: int
    cube_qpos: int  # first qpos address of the cube joint(s)
    cube_dof: int  # first dof address of the cube joint(s)
    cube_half_size_m: np.ndarray  # (3,)
    cube_start_m: np.ndarray  # (3,) centre at rest
    pusher_on_cube: SensorSlice
    table_on_cube: SensorSlice | None  # None in planar mode
    ee_start_m: np.ndarray  # (3,) EE site at the push start
    ee_start_rot: np.ndarray  # (3, 3)
    q_start_rad: np.ndarray  # (n_robot_joints,)
    kinematics: PandaKinematics | None  # None for the slider
    pusher_start_m: np.ndarray  # slider: carriage origin at q = 0

    def joint_positions(self, qpos: np.ndarray) -> np.ndarray:
        """The measured (link-side) joint angles (n, J) from a batch's qpos."""
        q = qpos[:, self.robot_qpos].copy()  # C order: the same bits at any batch size
        if len(self.elastic_joints):
            q[:, self.elastic_joints] += qpos[:, self.elastic_qpos]
        return q

    def joint_velocities(self, qvel: np.ndarray) -> np.ndarray:
        """The measured joint speeds (..., J) from qvel (..., nv)."""
        qd = qvel[..., self.robot_dof].copy()
        if len(self.elastic_joints):
            qd[..., self.elastic_joints] += qvel[..., self.elastic_dof]
        return qd

    @property
    def timestep_s(self) -> float:
        return float(self.model.opt.timestep)

    @property
    def gravity_mps2(self) -> float:
        return float(-self.model.opt.gravity[2])

    @property
    def cube_edges_m(self) -> tuple[float, float, float]:
        return tuple(float(2 * h) for h in self.cube_half_size_m)

    def new_batch(self, nsim: int, nthread: int) -> mujoco.batch.Batch:
        return mujoco.batch.Batch(self.model, nsim, nthread=nthread)

    def apply_labels(self, batch: mujoco.batch.Batch, mass_kg: np.ndarray, mu: np.ndarray,
                     pusher_mu: float | None = None) -> None:
        """Per-simulation cube mass (uniform solid: I = m a²/6 per axis) and table friction μ."""
        mass_kg = np.asarray(mass_kg, dtype=np.float64)
        mu = np.asarray(mu, dtype=np.float64)
        body_mass = batch.expand("body_mass")
        body_mass[:, self.cube_body] = mass_kg
        edges = 2 * self.cube_half_size_m
        inertia = batch.expand("body_inertia")
        inertia[:, self.cube_body] = mass_kg[:, None] / 12.0 * (np.sum(edges ** 2) - edges ** 2)
        friction = batch.expand("geom_friction")
        friction[:, self.cube_geom, 0] = mu
        if pusher_mu is not None:
            friction[:, self.pusher_geom, 0] = pusher_mu
            if pusher_mu == 0.0:
                # a frictionless pad: one normal constraint row instead of a degenerate cone
                batch.expand("geom_condim")[:, self.pusher_geom] = 1
        if self.mode is ContactMode.PLANAR:
            load_n = mu * mass_kg * self.gravity_mps2
            loss = batch.expand("dof_frictionloss")
            loss[:, self.cube_dof] = load_n
            loss[:, self.cube_dof + 1] = load_n
            loss[:, self.cube_dof + 2] = load_n * self.cube_half_size_m[0] * _YAW_FRICTION_ARM_PER_HALF_SIZE
        # mass changes the constraint scaling (invweight0) and subtree masses: recompute them
        batch.set_const()

    def set_initial_state(self, batch: mujoco.batch.Batch, speed_mps: float, cube_offset_m: np.ndarray,
                          damping_m: float) -> None:
        """Reset, place the cube (shifted along the push axis) and start the pusher in steady motion."""
        batch.reset(stage=mujoco.mjtStage.mjSTAGE_NONE)
        qpos, qvel = batch.bind("qpos"), batch.bind("qvel")
        axis = int(np.argmax(np.abs(PUSH_DIRECTION)))
        if self.mode is ContactMode.CONTACT:
            qpos[:, self.cube_qpos + axis] = self.cube_start_m[axis] + np.asarray(cube_offset_m)
        else:
            qpos[:, self.cube_qpos + axis] = np.asarray(cube_offset_m)  # slide joints start at 0
        if self.kind is SceneKind.SLIDER:
            qpos[:, self.robot_qpos[0]] = 0.0
            qvel[:, self.robot_dof[0]] = speed_mps
        else:
            model = self.model
            _, _, jac = self.kinematics.pose_and_jacobian(self.q_start_rad)
            twist = np.concatenate([speed_mps * PUSH_DIRECTION, np.zeros(3)])
            qd0, q_set = steady_motion_start(
                self.q_start_rad, jac, twist, kp=model.actuator_gainprm[:, 0],
                kv=-model.actuator_biasprm[:, 2], damping=model.dof_damping[self.robot_dof],
                frictionloss=model.dof_frictionloss[self.robot_dof], damping_m=damping_m)
            qpos[:, self.robot_qpos] = self.q_start_rad
            qvel[:, self.robot_dof] = qd0
            batch.bind("act")[:] = q_set
        batch.forward()


def _sensor(model: mujoco.MjModel, name: str) -> SensorSlice:
    sensor = model.sensor(name)
    adr, dim = int(sensor.adr[0]), int(sensor.dim[0])
    if dim != 4:
        raise InputError(f"sensor {name!r} must report data=\"found force\" (4 values), has {dim}",
                         path=ASSETS_DIR)
    return SensorSlice(adr, slice(adr + 1, adr + 4))


# Profile parameters that change the compiled model, per scene kind (the slider has no arm).
_MODEL_GROUPS = {SceneKind.PANDA: ("arm", "scene"), SceneKind.SLIDER: ("scene",)}
_PANDA_JOINTS = tuple(f"joint{i}" for i in range(1, 8))  # actuators share the joints' names


def load_scene(kind: SceneKind, mode: ContactMode, profile: RobotProfile | None = None) -> Scene:
    """The scene ``assets/<kind>_<mode>.xml`` built with ``profile`` (default: the shipped one),
    compiled once per process for each distinct set of the values it depends on."""
    profile = default_profile() if profile is None else profile
    if not isinstance(profile, RobotProfile):
        raise InputError(f"a scene needs a RobotProfile, got {type(profile).__name__}")
    groups = _MODEL_GROUPS[kind]
    key = tuple((name, value) for name, value in profile.values if PARAMETERS[name].group in groups)
    return _compiled_scene(kind, mode, key)


def _build_model(kind: SceneKind, mode: ContactMode, values: dict) -> mujoco.MjModel:
    """The MJCF of ``kind``/``mode`` with the profile's values written in, compiled."""
    spec = mujoco.MjSpec.from_file(str(ASSETS_DIR / f"{kind.value}_{mode.value}.xml"))
    if kind is SceneKind.PANDA:
        for i, name in enumerate(_PANDA_JOINTS):
            joint = spec.joint(name)
            joint.armature = values["joint_armature_kgm2"][i]
            damping = joint.damping  # an array in MjSpec: [damping, 0, 0]
            damping[0] = values["joint_damping_nms_per_rad"][i]
            joint.damping = damping
            joint.frictionloss = values["joint_frictionloss_nm"][i]
            stiffness = values["joint_stiffness_nm_per_rad"][i]
            if stiffness > 0:  # the gear spring: a second hinge on the same axis, link side
                spring_damping = values["joint_elastic_damping_nms_per_rad"][i]
                spec.body(f"link{i + 1}").add_joint(
                    name=f"{name}_elastic", type=mujoco.mjtJoint.mjJNT_HINGE, axis=joint.axis,
                    pos=joint.pos, stiffness=stiffness, damping=[spring_damping, 0, 0], armature=0.0,
                    frictionloss=0.0)
            # intvelocity: force = gain·act + bias, gain = kp, bias = [0, −kp, −kv]
            act = spec.actuator(name)
            kp, kv = values["impedance_kp_nm_per_rad"][i], values["impedance_kd_nms_per_rad"][i]
            gain, bias = act.gainprm, act.biasprm
            gain[0], bias[1], bias[2] = kp, -kp, -kv
            act.gainprm, act.biasprm = gain, bias
    pusher = spec.geom("pusher")
    solref = pusher.solref
    solref[0] = values["pad_solref_timeconst_s"]
    pusher.solref = solref
    cube_geom = spec.geom("cube")  # its priority sets the cube-table contact (the pad's, pad-cube)
    cube_solref = cube_geom.solref
    cube_solref[0] = values["cube_contact_solref_timeconst_s"]
    cube_geom.solref = cube_solref
    # Move the cube to the profile's centre and the push start by the same amount, so the gap
    # (and the time to contact) stays the MJCF's. Exact when the profile equals the MJCF.
    cube = spec.body("cube")
    pos = cube.pos.copy()
    shift = np.array([values["cube_center_x_m"] - pos[0], values["cube_center_y_m"] - pos[1], 0.0])
    pos[0], pos[1] = values["cube_center_x_m"], values["cube_center_y_m"]
    cube.pos = pos
    start = spec.site("push_start") if kind is SceneKind.PANDA else spec.body("carriage")
    if shift.any():
        start.pos = start.pos + shift
    return spec.compile()


@functools.lru_cache(maxsize=64)  # a calibration search compiles many variants: bound the memory
def _compiled_scene(kind: SceneKind, mode: ContactMode, key: tuple) -> Scene:
    model = _build_model(kind, mode, dict(key))
    return _scene_from_model(kind, mode, model)


def _scene_from_model(kind: SceneKind, mode: ContactMode, model: mujoco.MjModel) -> Scene:
    """Resolve the ids and the start pose of a compiled scene."""
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    if kind is SceneKind.PANDA:
        names = [f"joint{i}" for i in range(1, 8)]
    else:
        names = ["pusher_y"]
    joints = [model.joint(n) for n in names]
    robot_qpos = np.array([int(j.qposadr[0]) for j in joints])
    robot_dof = np.array([int(j.dofadr[0]) for j in joints])
    elastic = [(i, model.joint(f"{n}_elastic")) for i, n in enumerate(names)
               if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"{n}_elastic") >= 0]
    elastic_joints = np.array([i for i, _ in elastic], dtype=np.int64)
    elastic_qpos = np.array([int(j.qposadr[0]) for _, j in elastic], dtype=np.int64)
    elastic_dof = np.array([int(j.dofadr[0]) for _, j in elastic], dtype=np.int64)
    cube_joint = model.joint("cube" if mode is ContactMode.CONTACT else "cube_x")
    cube_body = model.body("cube").id
    cube_geom = model.geom("cube")
    ee_site = model.site("ee").id
    kinematics = None
    if kind is SceneKind.PANDA:
        start = model.site("push_start").id
        ee_start = data.site_xpos[start].copy()
        ee_rot = data.site_xmat[start].reshape(3, 3).copy()
        kinematics = panda_kinematics()
        lower, upper = model.jnt_range[[j.id for j in joints]].T
        q_start = kinematics.inverse(ee_start, ee_rot, _READY_POSE_RAD, lower=lower, upper=upper)
        pusher_start = ee_start
    else:
        ee_start = data.site_xpos[ee_site].copy()
        ee_rot = data.site_xmat[ee_site].reshape(3, 3).copy()
        q_start = np.zeros(1)
        pusher_start = data.xpos[model.body("carriage").id].copy()
    return Scene(
        kind=kind, mode=mode, model=model, n_robot_joints=len(names), robot_qpos=robot_qpos,
        robot_dof=robot_dof, elastic_joints=elastic_joints, elastic_qpos=elastic_qpos,
        elastic_dof=elastic_dof, cube_body=cube_body, cube_geom=cube_geom.id,
        pusher_geom=model.geom("pusher").id, cube_qpos=int(cube_joint.qposadr[0]),
        cube_dof=int(cube_joint.dofadr[0]), cube_half_size_m=cube_geom.size.copy(),
        cube_start_m=data.xpos[cube_body].copy(), pusher_on_cube=_sensor(model, "pusher_on_cube"),
        table_on_cube=_sensor(model, "table_on_cube") if mode is ContactMode.CONTACT else None,
        ee_start_m=ee_start, ee_start_rot=ee_rot, q_start_rad=q_start, kinematics=kinematics,
        pusher_start_m=pusher_start,
    )
