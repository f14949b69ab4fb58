"""Panda forward kinematics and Jacobian in numpy, read from the packaged MJCF.

The real robot reports joint positions and speeds; its end-effector (EE) twist is J(q)·q̇. This
module computes exactly that without MuJoCo (it parses ``assets/panda.xml`` with ElementTree), so
the real-robot logger can use the same kinematic model as the simulator, and the simulator's
100 Hz controller can evaluate it for a whole batch of pushes in a few vectorised numpy calls.

All functions accept leading batch dimensions: ``q`` is (..., 7).
"""
from __future__ import annotations

import functools
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from phypush_data.errors import InputError

# The Panda MJCF lives with the scene it is part of (sim/assets); this module only reads it.
ASSETS_DIR = Path(__file__).resolve().parent.parent / "sim" / "assets"
PANDA_XML = ASSETS_DIR / "panda.xml"


def quat_wxyz_to_matrix(quat_wxyz: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) from unit quaternions (..., 4) in MuJoCo's (w, x, y, z)."""
    q = np.asarray(quat_wxyz, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = np.moveaxis(q, -1, 0)
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def matrix_to_quat_xyzw(rot: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4) as (x, y, z, w) with w ≥ 0 from rotation matrices (..., 3, 3).

    Uses the largest of the four squared components as pivot, so it is accurate for every
    rotation (the plain trace formula loses precision near 180°, and a hand pointing down is
    exactly 180° about x)."""
    r = np.asarray(rot, dtype=np.float64)
    m00, m11, m22 = r[..., 0, 0], r[..., 1, 1], r[..., 2, 2]
    squares = np.stack([1 + m00 + m11 + m22, 1 + m00 - m11 - m22,
                        1 - m00 + m11 - m22, 1 - m00 - m11 + m22], -1)  # 4 w², 4 x², 4 y², 4 z²
    pivot = np.argmax(squares, axis=-1)
    s = 2.0 * np.sqrt(np.maximum(np.take_along_axis(squares, pivot[..., None], -1)[..., 0], 1e-300))
    d21, d02, d10 = r[..., 2, 1] - r[..., 1, 2], r[..., 0, 2] - r[..., 2, 0], r[..., 1, 0] - r[..., 0, 1]
    s21, s02, s10 = r[..., 2, 1] + r[..., 1, 2], r[..., 0, 2] + r[..., 2, 0], r[..., 1, 0] + r[..., 0, 1]
    candidates = np.stack([
        np.stack([d21 / s, d02 / s, d10 / s, s / 4], -1),     # pivot w
        np.stack([s / 4, s10 / s, s02 / s, d21 / s], -1),     # pivot x
        np.stack([s10 / s, s / 4, s21 / s, d02 / s], -1),     # pivot y
        np.stack([s02 / s, s21 / s, s / 4, d10 / s], -1),     # pivot z
    ], -2)
    quat = np.take_along_axis(candidates, pivot[..., None, None], -2)[..., 0, :]
    quat = np.where(quat[..., 3:4] < 0, -quat, quat)
    return quat / np.linalg.norm(quat, axis=-1, keepdims=True)


def rotation_error_vector(rot_ref: np.ndarray, rot: np.ndarray) -> np.ndarray:
    """World-frame rotation vector (axis·angle, rad) that turns ``rot`` into ``rot_ref``.

    Small-angle form ½·vee(R_e − R_eᵀ) with R_e = R_ref·Rᵀ: exact to first order, smooth, and the
    controller only ever sees errors of a few milliradians."""
    err = np.asarray(rot_ref) @ np.swapaxes(np.asarray(rot), -1, -2)
    return 0.5 * np.stack([err[..., 2, 1] - err[..., 1, 2], err[..., 0, 2] - err[..., 2, 0],
                           err[..., 1, 0] - err[..., 0, 1]], -1)


def _vector(element: ET.Element, name: str, default: str, width: int) -> np.ndarray:
    values = np.array([float(v) for v in element.get(name, default).split()], dtype=np.float64)
    if values.shape != (width,):
        raise InputError(f"attribute {name}={element.get(name)!r} of <{element.tag} "
                         f"name={element.get('name')!r}> needs {width} numbers", path=PANDA_XML)
    return values


@dataclass(frozen=True)
class PandaKinematics:
    """A serial chain: body i sits at (pos_i, rot_i) in its parent; joint i turns about axis_i
    through the origin of its body. The EE is a site on the last body."""

    body_pos_m: np.ndarray  # (B, 3) body origin in its parent frame
    body_rot: np.ndarray  # (B, 3, 3) body orientation in its parent frame
    joint_body: tuple[int, ...]  # (7,) index of the body each joint moves
    joint_axis: np.ndarray  # (7, 3) unit axis in its body frame
    joint_names: tuple[str, ...]
    site_pos_m: np.ndarray  # (3,) EE site in the last body
    site_rot: np.ndarray  # (3, 3)

    @property
    def n_joints(self) -> int:
        return len(self.joint_body)

    @classmethod
    def from_mjcf(cls, path: str | Path = PANDA_XML, *, base: str = "link0", site: str = "ee") -> PandaKinematics:
        """Read the chain from ``base`` down to the body holding ``site``."""
        root = ET.parse(path).getroot()
        start = next((b for b in root.iter("body") if b.get("name") == base), None)
        if start is None:
            raise InputError(f"no body named {base!r}", path=path)
        chain: list[ET.Element] = []
        site_element = None
        body: ET.Element | None = start
        while body is not None:
            chain.append(body)
            site_element = next((s for s in body.findall("site") if s.get("name") == site), None)
            if site_element is not None:
                break
            children = body.findall("body")
            if len(children) > 1:
                raise InputError(f"body {body.get('name')!r} branches; a serial chain is needed", path=path)
            body = children[0] if children else None
        if site_element is None:
            raise InputError(f"no site {site!r} below body {base!r}", path=path)
        pos, rot, joint_body, axes, names = [], [], [], [], []
        for i, b in enumerate(chain):
            for unsupported in ("euler", "axisangle", "xyaxes", "zaxis"):
                if b.get(unsupported) is not None:
                    raise InputError(f"body {b.get('name')!r} uses {unsupported}=; write pos/quat",
                                     path=path)
            pos.append(_vector(b, "pos", "0 0 0", 3))
            rot.append(quat_wxyz_to_matrix(_vector(b, "quat", "1 0 0 0", 4)))
            for joint in b.findall("joint"):
                if joint.get("type", "hinge") != "hinge" or np.any(_vector(joint, "pos", "0 0 0", 3)):
                    raise InputError(f"joint {joint.get('name')!r} must be a hinge through its body "
                                     "origin", path=path)
                axis = _vector(joint, "axis", "0 0 1", 3)
                joint_body.append(i)
                axes.append(axis / np.linalg.norm(axis))
                names.append(joint.get("name", f"joint{len(names) + 1}"))
        return cls(np.array(pos), np.array(rot), tuple(joint_body), np.array(axes), tuple(names),
                   _vector(site_element, "pos", "0 0 0", 3),
                   quat_wxyz_to_matrix(_vector(site_element, "quat", "1 0 0 0", 4)))

    def _chain(self, q: np.ndarray):
        """World pose of the EE site plus every joint's world origin and axis."""
        q = np.asarray(q, dtype=np.float64)
        if q.shape[-1] != self.n_joints:
            raise InputError(f"joint positions need {self.n_joints} columns, got shape {q.shape}")
        lead = q.shape[:-1]
        p = np.zeros(lead + (3,))
        r = np.broadcast_to(np.eye(3), lead + (3, 3))
        origins, axes = [], []
        joint_of_body = {b: j for j, b in enumerate(self.joint_body)}
        for i in range(len(self.body_pos_m)):
            p = p + r @ self.body_pos_m[i]
            r = r @ self.body_rot[i]
            j = joint_of_body.get(i)
            if j is not None:
                axis_world = r @ self.joint_axis[j]
                origins.append(p)
                axes.append(axis_world)
                r = r @ _axis_rotation(self.joint_axis[j], q[..., j])
        p_ee = p + r @ self.site_pos_m
        r_ee = r @ self.site_rot
        return p_ee, r_ee, np.stack(origins, -2), np.stack(axes, -2)

    def forward(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """EE position (..., 3) [m] and orientation matrix (..., 3, 3), world frame."""
        p_ee, r_ee, _, _ = self._chain(q)
        return p_ee, r_ee

    def pose_and_jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """EE position, orientation and the (..., 6, 7) geometric Jacobian (rows: linear, angular)."""
        p_ee, r_ee, origins, axes = self._chain(q)
        linear = np.cross(axes, p_ee[..., None, :] - origins)  # (..., 7, 3)
        return p_ee, r_ee, np.concatenate([np.swapaxes(linear, -1, -2), np.swapaxes(axes, -1, -2)], -2)

    def ee_state(self, q: np.ndarray, qd: np.ndarray):
        """EE position [m], orientation (x, y, z, w), linear [m/s] and angular [rad/s] velocity = J(q)·q̇."""
        p_ee, r_ee, jac = self.pose_and_jacobian(q)
        twist = (jac @ np.asarray(qd, dtype=np.float64)[..., None])[..., 0]
        return p_ee, matrix_to_quat_xyzw(r_ee), twist[..., :3], twist[..., 3:]

    def inverse(self, p_target_m: np.ndarray, rot_target: np.ndarray, q_init: np.ndarray, *,
                lower: np.ndarray, upper: np.ndarray, iterations: int = 200) -> np.ndarray:
        """Joint positions putting the EE at the target pose, by damped least squares from q_init.

        Deterministic (fixed iterations from a fixed start), used once per scene for the start pose."""
        q = np.array(q_init, dtype=np.float64)
        for _ in range(iterations):
            p, r, jac = self.pose_and_jacobian(q)
            err = np.concatenate([p_target_m - p, rotation_error_vector(rot_target, r)])
            if np.max(np.abs(err)) < 1e-12:
                break
            step = jac.T @ np.linalg.solve(jac @ jac.T + 1e-6 * np.eye(6), err)
            q = np.clip(q + step, lower, upper)
        p, r = self.forward(q)
        residual = max(np.max(np.abs(p_target_m - p)), np.max(np.abs(rotation_error_vector(rot_target, r))))
        if residual > 1e-6:
            raise InputError(f"the target pose is out of reach (residual {residual:.2e})", path=PANDA_XML)
        return q


def _axis_rotation(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rodrigues rotation (..., 3, 3) about a fixed unit axis by angles (...)."""
    angle = np.asarray(angle, dtype=np.float64)
    x, y, z = axis
    k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    s, c = np.sin(angle)[..., None, None], np.cos(angle)[..., None, None]
    return np.eye(3) + s * k + (1 - c) * (k @ k)


@functools.cache
def panda_kinematics() -> PandaKinematics:
    """The packaged Panda's kinematic model (parsed once per process)."""
    return PandaKinematics.from_mjcf(PANDA_XML)
