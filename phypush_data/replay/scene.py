"""Geometry of a replayed push: table, object, pusher pad and the Panda's links, with their poses.

The Panda's shapes and kinematic chain come from the simulator's MJCF (``sim/assets/panda.xml``,
via ``sim.kinematics``), so the replay draws exactly the arm that was simulated: each link's visual
primitives (capsules, cylinders, boxes) are placed with forward kinematics of the recorded joint
positions. Object poses are the simulator's when there is ground truth; a real push has no object
tracking, so the object is placed where the pad touches it at contact and moved with the pad
along the push axis afterwards (labelled as an estimate).
"""
from __future__ import annotations

import functools
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np

from phypush_data.records import ObjectGeometry, PushRecord
from phypush_data.robot.kinematics import (PANDA_XML, PandaKinematics, matrix_to_quat_xyzw, panda_kinematics,
                                         quat_wxyz_to_matrix)

# A table slab for the picture only: the simulated table is the infinite plane z = 0, drawn here as
# 1.2 m x 1.2 m under the workspace (the cube starts about 0.47 m in front of the base).
TABLE_CENTER_M = (0.45, 0.0, -0.01)
TABLE_HALF_SIZE_M = (0.6, 0.6, 0.01)
JOINT_MATCH_TOLERANCE_M = 0.01  # joints drawn only when FK reproduces the recorded EE position
IDENTITY_XYZW = np.array([0.0, 0.0, 0.0, 1.0])


@dataclass(frozen=True)
class SceneTrack:
    """Poses over a push's samples (world frame, quaternions x, y, z, w)."""

    ee_position_m: np.ndarray  # (n, 3)
    ee_orientation_xyzw: np.ndarray  # (n, 4)
    object_position_m: np.ndarray  # (n, 3)
    object_orientation_xyzw: np.ndarray  # (n, 4)
    object_pose_source: str  # "simulation" or how it was estimated
    ee_pose_source: str = "recorded"
    joint_position_rad: np.ndarray | None = None  # (n, J)


@dataclass(frozen=True)
class Primitive:
    """One visual shape in its link's frame. capsule: from ``translation_m`` along local +z for
    ``length_m`` (Rerun's convention); cylinder and box: centred at ``translation_m``."""

    kind: str  # capsule | cylinder | box
    translation_m: np.ndarray  # (3,)
    quat_xyzw: np.ndarray  # (4,)
    radius_m: float = 0.0
    length_m: float = 0.0
    half_size_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rgba: tuple[float, float, float, float] = (0.92, 0.92, 0.95, 1.0)


@dataclass(frozen=True)
class RobotModel:
    kinematics: PandaKinematics
    link_names: tuple[str, ...]  # one per body of the chain, base first
    primitives: tuple[tuple[Primitive, ...], ...]  # per link
    pad_half_size_m: tuple[float, float, float]  # pusher pad, centred on the EE site, EE axes
    push_start_m: np.ndarray  # (3,) where the pusher starts (MJCF site "push_start")
    push_start_xyzw: np.ndarray  # (4,)

    def link_poses(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World positions (B, n, 3) and quaternions (B, n, 4) of every link for joints q (n, J)."""
        kin = self.kinematics
        q = np.asarray(q, dtype=np.float64)
        n = q.shape[0]
        p, r = np.zeros((n, 3)), np.broadcast_to(np.eye(3), (n, 3, 3))
        joint_of_body = {b: j for j, b in enumerate(kin.joint_body)}
        positions, rotations = [], []
        for i in range(len(kin.body_pos_m)):
            p = p + r @ kin.body_pos_m[i]
            r = r @ kin.body_rot[i]
            j = joint_of_body.get(i)
            if j is not None:  # the body frame turns with its joint; its geoms are fixed in it
                r = r @ _rotation_about(kin.joint_axis[j], q[:, j])
            positions.append(p)
            rotations.append(r)
        return np.stack(positions), matrix_to_quat_xyzw(np.stack(rotations))

    def joints_match(self, q0: np.ndarray, ee_position_m: np.ndarray) -> bool:
        """Whether joint positions belong to this arm: FK must land on the recorded EE position."""
        q0 = np.asarray(q0, dtype=np.float64)
        if q0.shape != (self.kinematics.n_joints,) or not np.isfinite(q0).all():
            return False
        p, _ = self.kinematics.forward(q0)
        return bool(np.linalg.norm(p - np.asarray(ee_position_m)) <= JOINT_MATCH_TOLERANCE_M)


def _rotation_about(axis: np.ndarray, angle_rad: np.ndarray) -> np.ndarray:
    """(n, 3, 3) rotations about one fixed unit axis (Rodrigues)."""
    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    s, c = np.sin(angle_rad)[:, None, None], np.cos(angle_rad)[:, None, None]
    return np.eye(3) + s * k + (1.0 - c) * (k @ k)


def _floats(text: str | None) -> np.ndarray | None:
    return None if text is None else np.array([float(x) for x in text.split()], dtype=np.float64)


def _defaults(root: ET.Element) -> dict[str, dict[str, str]]:
    """Geom attributes of each MJCF default class, nested classes inheriting from their parent."""
    out: dict[str, dict[str, str]] = {}

    def walk(element: ET.Element, inherited: dict[str, str]) -> None:
        for child in element.findall("default"):
            attrs = dict(inherited)
            geom = child.find("geom")
            if geom is not None:
                attrs.update(geom.attrib)
            out[child.get("class", "main")] = attrs
            walk(child, attrs)

    walk(root, {})  # the top <default> has no class: MuJoCo calls it "main"
    return out


def _z_to(u: np.ndarray) -> np.ndarray:
    """Quaternion (x, y, z, w) turning +z onto the unit vector u."""
    z = np.array([0.0, 0.0, 1.0])
    c = float(np.dot(z, u))
    if c < -1 + 1e-12:
        return np.array([1.0, 0.0, 0.0, 0.0])  # half turn about x
    axis = np.cross(z, u)
    q = np.array([axis[0], axis[1], axis[2], 1.0 + c])
    return q / np.linalg.norm(q)


def _primitive(attrs: dict[str, str]) -> Primitive | None:
    kind = attrs.get("type", "sphere")
    size = _floats(attrs.get("size")) if attrs.get("size") else np.zeros(3)
    rgba = tuple(float(x) for x in attrs["rgba"].split()) if "rgba" in attrs else Primitive.rgba
    pos = _floats(attrs.get("pos")) if attrs.get("pos") else np.zeros(3)
    quat_wxyz = _floats(attrs.get("quat")) if attrs.get("quat") else np.array([1.0, 0, 0, 0])
    rot = quat_wxyz_to_matrix(quat_wxyz)
    if kind in ("capsule", "cylinder"):
        if attrs.get("fromto"):
            ft = _floats(attrs["fromto"])
            a, b = ft[:3], ft[3:]
            length = float(np.linalg.norm(b - a))
            u = (b - a) / length if length > 0 else np.array([0.0, 0.0, 1.0])
            quat = _z_to(u)
            center = 0.5 * (a + b)
        else:  # pos + half length along the geom's own z
            length = 2.0 * float(size[1])
            quat = matrix_to_quat_xyzw(rot)
            center, u = pos, rot[:, 2]
        radius = float(size[0])
        if kind == "capsule":  # Rerun's capsule runs from its origin along +z
            return Primitive("capsule", center - 0.5 * length * u, quat, radius, length, rgba=rgba)
        return Primitive("cylinder", center, quat, radius, length, rgba=rgba)
    if kind == "box":
        return Primitive("box", pos, matrix_to_quat_xyzw(rot), half_size_m=tuple(float(x) for x in size[:3]), rgba=rgba)
    return None  # spheres, meshes, planes: the Panda MJCF has none on its links


@functools.cache
def panda_model() -> RobotModel:
    """The simulator's Panda: kinematic chain plus visual primitives per link (parsed once)."""
    kin = panda_kinematics()
    root = ET.parse(PANDA_XML).getroot()
    defaults = _defaults(root)
    body = next(b for b in root.iter("body") if b.get("name") == "link0")
    names, prims, site, pad = [], [], None, None
    while body is not None:  # the same serial walk kinematics.py does: link0 down to the EE site
        names.append(body.get("name", f"body{len(names)}"))
        shapes = []
        for geom in body.findall("geom"):
            attrs = dict(defaults.get(geom.get("class", ""), {}))
            attrs.update(geom.attrib)
            if geom.get("name") == "pusher":
                pad = attrs
                continue
            shape = _primitive(attrs)
            if shape is not None:
                shapes.append(shape)
        prims.append(tuple(shapes))
        site = next((s for s in body.findall("site") if s.get("name") == "ee"), None)
        children = body.findall("body")
        body = children[0] if site is None and children else None
    if len(names) != len(kin.body_pos_m):
        raise RuntimeError("panda.xml chain differs from sim.kinematics")  # pragma: no cover - same file
    start = next(s for s in root.iter("site") if s.get("name") == "push_start")
    start_xyzw = matrix_to_quat_xyzw(quat_wxyz_to_matrix(_floats(start.get("quat", "1 0 0 0"))))
    pad_half = tuple(float(x) for x in _floats(pad["size"])) if pad else (0.06, 0.005, 0.02)
    return RobotModel(kin, tuple(names), tuple(prims), pad_half, _floats(start.get("pos")), start_xyzw)


def object_half_extent_m(geometry: ObjectGeometry, d: np.ndarray) -> float:
    """Half the object's extent along the push direction (axis-aligned box or upright cylinder)."""
    size = np.asarray(geometry.size_m, dtype=np.float64)
    if geometry.shape == "box" and size.shape == (3,):
        return float(0.5 * np.abs(d) @ size)
    if geometry.shape == "cylinder" and size.size >= 1:
        return float(size[0])
    return 0.075


def object_height_m(geometry: ObjectGeometry) -> float:
    size = np.asarray(geometry.size_m, dtype=np.float64)
    if geometry.shape == "box" and size.shape == (3,):
        return float(size[2])
    if geometry.shape == "cylinder" and size.size >= 2:
        return float(size[1])
    return 0.15


def pad_half_extent_m(orientation_xyzw: np.ndarray, d: np.ndarray) -> float:
    """Half the pad's thickness along d for an EE orientation."""
    q = np.asarray(orientation_xyzw, dtype=np.float64)
    rot = quat_wxyz_to_matrix(np.array([q[3], q[0], q[1], q[2]]))
    return float(np.abs(d @ rot) @ np.asarray(panda_model().pad_half_size_m))


def _pushed_object(ee_position_m: np.ndarray, ee_orientation_xyzw: np.ndarray, d: np.ndarray,
                   geometry: ObjectGeometry, contact_index: int | None,
                   x_obj_m: np.ndarray | None) -> np.ndarray:
    """Object centre over time: touching the pad at contact, then displaced along d by x_obj_m
    (integrated object velocity) or, without it, by the pad's own advance."""
    n = len(ee_position_m)
    k = contact_index if contact_index is not None and 0 <= contact_index < n else n - 1
    gap = pad_half_extent_m(ee_orientation_xyzw[k], d) + object_half_extent_m(geometry, d)
    at_contact = ee_position_m[k] + gap * d
    at_contact[2] = 0.5 * object_height_m(geometry)
    if x_obj_m is None:
        advance = np.clip((ee_position_m - ee_position_m[k]) @ d, 0.0, None)
        advance[:k] = 0.0
    else:
        advance = x_obj_m - x_obj_m[k]
    return at_contact + advance[:, None] * d


def _aligned(t_from: np.ndarray, values: np.ndarray, t_to: np.ndarray) -> np.ndarray:
    """values sampled at t_from, taken at the nearest earlier-or-equal sample of t_to."""
    idx = np.clip(np.searchsorted(t_from, t_to, side="right") - 1, 0, len(t_from) - 1)
    return values[idx]


def track_from_record(push: PushRecord, d: np.ndarray, *, contact_index: int | None) -> SceneTrack:
    ee = push.ee
    pos, quat = np.asarray(ee.position_m, float), np.asarray(ee.orientation_xyzw, float)
    joints = ee.joint_position_rad
    if push.truth is not None and len(push.truth) > 0:
        t_tr = np.asarray(push.truth.t_ns, np.int64)
        t_ee = np.asarray(ee.t_ns, np.int64)
        obj = _aligned(t_tr, np.asarray(push.truth.position_m, float), t_ee)
        obj_q = _aligned(t_tr, np.asarray(push.truth.orientation_xyzw, float), t_ee)
        return SceneTrack(pos, quat, obj, obj_q, "simulation", joint_position_rad=joints)
    obj = _pushed_object(pos, quat, d, push.header.geometry, contact_index, None)
    return SceneTrack(pos, quat, obj, np.tile(IDENTITY_XYZW, (len(pos), 1)),
                      "estimated (no object tracking): touching the pad at contact, then moved with it",
                      joint_position_rad=joints)


def track_along_axis(x_ee_m: np.ndarray, d: np.ndarray, geometry: ObjectGeometry, *, contact_index: int | None,
                     v_obj_mps: np.ndarray | None, t_s: np.ndarray) -> SceneTrack:
    """A dataset keeps displacements along the push axis only: rebuild poses from the simulator's
    start pose (MJCF site ``push_start``) moved along d."""
    model = panda_model()
    n = len(x_ee_m)
    pos = model.push_start_m + np.nan_to_num(np.asarray(x_ee_m, float))[:, None] * d
    quat = np.tile(model.push_start_xyzw, (n, 1))
    x_obj = None
    if v_obj_mps is not None:
        v = np.nan_to_num(np.asarray(v_obj_mps, float))
        x_obj = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t_s))])
    obj = _pushed_object(pos, quat, d, geometry, contact_index, x_obj)
    how = "reconstructed along the push axis from the dataset's displacement"
    return SceneTrack(pos, quat, obj, np.tile(IDENTITY_XYZW, (n, 1)),
                      how + (" and object velocity" if x_obj is not None else " (object moved with the pad)"),
                      ee_pose_source=how)
