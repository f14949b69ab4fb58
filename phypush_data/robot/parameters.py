"""The parameters a robot profile holds: name, unit, size, valid range, and who reads each one.

The registry is the single list of what a ``phypush-robot-profile/1`` file contains; profile.py
reads, validates and writes files against it. The values themselves live only in the profiles
(``profiles/franka_panda.toml`` ships the default).

A parameter added after the format's first release has a ``neutral`` value, the one that changes
nothing (a rigid joint: stiffness 0). A file without it reads as neutral, and a profile at it
writes without it, so files and content ids written before the parameter existed stay valid.
"""
from __future__ import annotations

import datetime
import json
import math
import re
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from phypush_data.errors import InputError

_ELEMENT = re.compile(r"^([a-z0-9_]+)(?:\[(\d+)\])?$")


class ProfileError(InputError):
    """A robot profile that cannot be read, or a value that does not fit its parameter."""


@dataclass(frozen=True)
class ParameterSpec:
    name: str
    unit: str  # the exact string a file must give ("1": dimensionless)
    size: int  # 1: a number; 7: one per joint
    lo: float  # inclusive range of every element
    hi: float
    doc: str
    # Who reads it: "arm" (the Panda model only; the slider scene ignores these), "scene" (contact
    # and cube pose), "loop" (the 100 Hz command / measurement loop in sim/push.py), "noise" (stored
    # only: plain simulation is noise-free, randomization applies it).
    group: str = "arm"
    # The value a profile written before this parameter existed has: one that changes nothing (a
    # parameter at it is left out of ``to_dict``, so older profiles keep their content id). None:
    # every profile must give it.
    neutral: float | None = None


def _spec(name, unit, size, lo, hi, group, doc, neutral=None) -> tuple[str, ParameterSpec]:
    return name, ParameterSpec(name, unit, size, float(lo), float(hi), doc, group, neutral)


# The registry. Its order is the order of a written file and of ``RobotProfile.values``.
PARAMETERS: dict[str, ParameterSpec] = dict([
    _spec("joint_armature_kgm2", "kg*m^2", 7, 0.0, 10.0, "arm",
          "rotor inertia reflected at each joint (MJCF joint armature)"),
    _spec("joint_damping_nms_per_rad", "N*m*s/rad", 7, 0.0, 100.0, "arm",
          "viscous joint damping, on top of the impedance's kd (MJCF joint damping)"),
    _spec("joint_frictionloss_nm", "N*m", 7, 0.0, 20.0, "arm",
          "dry (Coulomb) joint friction torque (MJCF frictionloss); each non-zero entry adds a constraint row"),
    # Series elasticity of each joint's gear (harmonic drive): a second hinge on the joint's axis, with
    # the rotor (joint_armature_kgm2), the friction and the impedance on the motor side (MuJoCo's
    # actuator reads its own hinge) and the link behind the spring; the robot measures the link
    # side. 0: a rigid joint (no extra hinge). Fitted to the real pushes it goes stiff (README). A stiff
    # spring needs a short time step: at 2 ms, with 5 N·m·s/rad across it, 3e4 N·m/rad on joints 1-4
    # (1e4 on 5-7) runs and 1e5 (3e4) does not; such pushes fail with reason "unstable" (measured).
    _spec("joint_stiffness_nm_per_rad", "N*m/rad", 7, 0.0, 1e6, "arm",
          "gear stiffness between rotor and link (0: rigid); the link angle is measured", neutral=0.0),
    _spec("joint_elastic_damping_nms_per_rad", "N*m*s/rad", 7, 0.0, 100.0, "arm",
          "viscous damping across that gear spring (ignored where the joint is rigid)", neutral=0.0),
    _spec("impedance_kp_nm_per_rad", "N*m/rad", 7, 1.0, 5000.0, "arm",
          "joint impedance stiffness: tau = kp (q_d - q) - kd q_dot (panda-py default 600 600 600 600 250 150 50)"),
    _spec("impedance_kd_nms_per_rad", "N*m*s/rad", 7, 0.0, 500.0, "arm",
          "joint impedance damping on the measured speed (panda-py default 50 50 50 20 20 20 10)"),
    _spec("command_latency_s", "s", 1, 0.0, 0.02, "loop",
          "delay from computing a 100 Hz joint-speed command to applying it (rounded to physics steps)"),
    _spec("measurement_filter_s", "s", 1, 0.0, 0.1, "loop",
          "time constant of a first-order low-pass on the joint speeds the robot reports "
          "(and so on the EE velocity J q_dot); 0: none. Measurement only: the physics is unchanged"),
    _spec("speed_scale", "1", 1, 0.8, 1.2, "loop",
          "actual steady push speed / commanded (the recorded command stays the nominal one)"),
    # MuJoCo clamps a solref time constant to >= 2 physics steps (4 ms here): below that a search
    # would see a flat objective
    _spec("pad_solref_timeconst_s", "s", 1, 0.004, 0.1, "scene",
          "time constant of the pusher pad's contact (MJCF solref[0]; damping ratio stays the MJCF's)"),
    # Added in session 6, so older profiles read at the MJCF's value. It is the table surface's
    # compliance as much as the arm's, so a lab fits it per surface if the surfaces differ.
    _spec("cube_contact_solref_timeconst_s", "s", 1, 0.004, 0.1, "scene",
          "time constant of the cube-table contact (MJCF solref[0] of the cube geom; friction builds this fast)",
          neutral=0.02),
    _spec("cube_center_x_m", "m", 1, 0.35, 0.65, "scene",
          "cube centre in front of the robot base; the push start follows it with the same gap"),
    _spec("cube_center_y_m", "m", 1, -0.25, 0.25, "scene",
          "cube centre along the push axis (base +Y); the push start follows it with the same gap"),
    _spec("noise_sigma_mps", "m/s", 1, 0.0, 0.02, "noise",
          "std of the AR(2) sensor noise of the measured EE velocity (not applied by plain simulation)"),
    _spec("noise_ar1", "1", 1, -2.0, 2.0, "noise", "AR(2) coefficient phi1 of that noise"),
    _spec("noise_ar2", "1", 1, -1.0, 1.0, "noise", "AR(2) coefficient phi2 of that noise"),
])


class BadValue(Exception):
    """What is wrong with one value; the caller adds the file and the key to make a ProfileError."""


def _number(x: Any) -> float:
    # bool is an int in Python, but `true` is no torque
    if isinstance(x, bool) or not isinstance(x, (int, float, np.integer, np.floating)):
        raise BadValue(f"expected a number, got {type(x).__name__} {x!r}")
    return float(x)


def normalise_value(spec: ParameterSpec, raw: Any) -> float | tuple[float, ...]:
    """The canonical value (float or tuple of floats) of ``raw``, or BadValue."""
    if spec.size == 1:
        if isinstance(raw, (list, tuple, np.ndarray)):
            raise BadValue(f"expected one number, got a list of {len(raw)}")
        values = (_number(raw),)
    else:
        if not isinstance(raw, (list, tuple, np.ndarray)) or np.ndim(raw) != 1:
            raise BadValue(f"expected a list of {spec.size} numbers (one per joint), got {raw!r}")
        if len(raw) != spec.size:
            raise BadValue(f"expected {spec.size} numbers (one per joint), got {len(raw)}")
        values = tuple(_number(x) for x in raw)
    for i, v in enumerate(values):
        where = f" (element {i})" if spec.size > 1 else ""
        if not math.isfinite(v):
            raise BadValue(f"{v} is not a finite number{where}")
        if not spec.lo <= v <= spec.hi:
            raise BadValue(f"{v:g} {spec.unit} is outside [{spec.lo:g}, {spec.hi:g}]{where}")
    return values[0] if spec.size == 1 else values


def plain_provenance(value: Any, key: str) -> Any:
    """``fitted_on`` content as TOML- and JSON-compatible types (TOML dates become ISO strings)."""
    if isinstance(value, Mapping):
        return {str(k): plain_provenance(v, f"{key}.{k}") for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain_provenance(v, f"{key}[{i}]") for i, v in enumerate(value)]
    if isinstance(value, (datetime.date, datetime.time)):
        return value.isoformat()
    if isinstance(value, (bool, str, int, float)):
        return value
    if isinstance(value, (np.integer, np.floating, np.bool_)):
        return value.item()
    raise BadValue(f"{key}: {type(value).__name__} cannot be stored in a profile (use numbers, strings, lists, tables)")


def parse_elements(names: Sequence[str]) -> list[tuple[str, int | None]]:
    if isinstance(names, str):
        raise ProfileError(f"parameter names must be a sequence of names, got the string {names!r}")
    out = []
    for token in names:
        match = _ELEMENT.match(str(token))
        if not match or match.group(1) not in PARAMETERS:
            raise ProfileError(f"parameters.{token}: unknown parameter or element (use 'name' or 'name[i]', "
                               f"i 0-based)")
        name, index = match.group(1), match.group(2)
        if index is not None:
            index = int(index)
            if not 0 <= index < PARAMETERS[name].size:
                raise ProfileError(f"parameters.{token}: element {index} outside 0..{PARAMETERS[name].size - 1}")
        out.append((name, index))
    return out


def vector_bounds(names: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) arrays matching ``RobotProfile.vector(names)``: the parameters' valid ranges."""
    lo, hi = [], []
    for name, index in parse_elements(names):
        n = PARAMETERS[name].size if index is None else 1
        lo += [PARAMETERS[name].lo] * n
        hi += [PARAMETERS[name].hi] * n
    return np.array(lo), np.array(hi)


def vector_labels(names: Sequence[str]) -> list[str]:
    """One label per element of ``vector(names)``: "name" or "name[i]"."""
    labels = []
    for name, index in parse_elements(names):
        size = PARAMETERS[name].size
        if index is not None:
            labels.append(f"{name}[{index}]")
        else:
            labels += [name] if size == 1 else [f"{name}[{i}]" for i in range(size)]
    return labels


def check_document_header(doc: Any, *, keys: Sequence[str], format_name: str, kind: str, fail) -> None:
    """The checks every versioned TOML document of ``robot/`` starts with: a table, no unknown
    top-level key, and exactly ``format_name``. ``kind`` names the document in the messages
    ("a profile"); ``fail(key, message)`` builds the error of its own type."""
    if not isinstance(doc, Mapping):
        raise fail("document", f"expected a table, got {type(doc).__name__}")
    unknown = [k for k in doc if k not in keys]
    if unknown:
        raise fail(unknown[0], f"unknown key ({kind} has {', '.join(keys)})")
    fmt = doc.get("format")
    if fmt is None:
        raise fail("format", f"missing ({kind} starts with format = {json.dumps(format_name)})")
    if fmt != format_name:
        raise fail("format", f"{fmt!r} is not a format this build reads (it reads {format_name!r})")
