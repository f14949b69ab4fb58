"""Robot profiles: one arm's physical parameters as data, in a versioned TOML file.

A profile is what the simulator needs to know about the robot beyond its kinematics: joint
dynamics, impedance gains, the control and measurement loop, contact compliance, where the cube
sits, and the sensor-noise model. The simulator builds its scene from a profile
(``sim/scene.py``), ``calibrate --fit`` writes one, and a lab shares its profile with its data.

File layout (``phypush-robot-profile/1``)::

    format = "phypush-robot-profile/1"
    name = "my_lab_panda"
    robot = "franka_panda"
    description = "..."                        # optional
    [parameters.joint_damping_nms_per_rad]     # every parameter of PARAMETERS, none other
    value = [4.0, 4.0, 4.0, 4.0, 4.0, 4.0, 4.0]   # size 7: per joint, joint1 first; size 1: a number
    unit = "N*m*s/rad"                          # must equal the parameter's unit string exactly
    [fitted_on]                                 # optional provenance (conditions, tool, date, scores)

Anything else (an unknown key, a unit that differs, the wrong size, a value outside the
parameter's range, NaN or inf, another format string) is a one-line ``ProfileError`` naming the
file and the key. Strict on purpose: a profile travels with data between labs, and a silently
ignored or mis-scaled entry would change every push simulated from it.

This module is numpy + the standard library only (no MuJoCo), so real-robot code can read
profiles too.
"""
from __future__ import annotations

import functools
import hashlib
import json
import os
import secrets
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
import tomli_w

from phypush_data.bounded import MIB, read_text_capped
from phypush_data.robot.parameters import (  # noqa: F401  (ParameterSpec, vector_*: public here too)
    PARAMETERS,
    BadValue,
    ParameterSpec,
    check_document_header,
    ProfileError,
    normalise_value,
    parse_elements,
    plain_provenance,
    vector_bounds,
    vector_labels,
)

PROFILE_FORMAT = "phypush-robot-profile/1"
ROBOTS = ("franka_panda",)
PROFILES_DIR = Path(__file__).resolve().parent / "profiles"
DEFAULT_PROFILE_PATH = PROFILES_DIR / "franka_panda.toml"
N_JOINTS = 7

_TOP_KEYS = ("format", "name", "robot", "description", "parameters", "fitted_on")
_PARAMETER_KEYS = ("value", "unit")


@dataclass(frozen=True)
class RobotProfile:
    """An immutable, hashable, validated profile. Build variants with ``replace`` / ``with_vector``,
    or ``dataclasses.replace`` for the name, description and ``fitted_on`` (re-validated)."""

    name: str
    robot: str
    # ((name, value), ...) in PARAMETERS order; value a float or a tuple of 7 floats. A mapping is
    # accepted too and normalised. Read with .get(name).
    values: tuple[tuple[str, float | tuple[float, ...]], ...]
    # Provenance of a fit (conditions, tool and version, date, scores); None for a hand-made
    # profile. A plain dict for JSON's sake: treat it as read-only. Not part of the hash.
    fitted_on: dict | None = field(default=None, hash=False)
    description: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name.strip():
            raise ProfileError(f"name: must be a non-empty string, got {self.name!r}")
        if self.robot not in ROBOTS:
            raise ProfileError(f"robot: {self.robot!r} is not a known robot (known: {', '.join(ROBOTS)})")
        if not isinstance(self.description, str):
            raise ProfileError(f"description: must be a string, got {type(self.description).__name__}")
        if isinstance(self.values, Mapping):
            given = dict(self.values)
        else:
            given = {}
            for item in self.values:
                if not (isinstance(item, (tuple, list)) and len(item) == 2) or item[0] in given:
                    raise ProfileError(f"values: expected unique (name, value) pairs, got {item!r}")
                given[item[0]] = item[1]
        unknown = [k for k in given if k not in PARAMETERS]
        if unknown:
            raise ProfileError(f"parameters.{unknown[0]}: unknown parameter (known: {', '.join(PARAMETERS)})")
        for k, spec in PARAMETERS.items():
            if k not in given and spec.neutral is not None:
                given[k] = spec.neutral if spec.size == 1 else (spec.neutral,) * spec.size
        missing = [k for k in PARAMETERS if k not in given]
        if missing:
            raise ProfileError(f"parameters.{missing[0]}: missing (a {PROFILE_FORMAT} profile gives every parameter)")
        normalised = []
        for name, spec in PARAMETERS.items():
            try:
                normalised.append((name, normalise_value(spec, given[name])))
            except BadValue as exc:
                raise ProfileError(f"parameters.{name}.value: {exc}") from None
        object.__setattr__(self, "values", tuple(normalised))
        phi1, phi2 = self.get("noise_ar1"), self.get("noise_ar2")
        if not (phi1 + phi2 < 1 and phi2 - phi1 < 1 and abs(phi2) < 1):
            raise ProfileError(f"parameters.noise_ar1/noise_ar2: AR(2) coefficients {phi1:g}, {phi2:g} "
                               "are not stationary (need phi1 + phi2 < 1, phi2 - phi1 < 1, |phi2| < 1)")
        if self.fitted_on is not None:
            if not isinstance(self.fitted_on, Mapping):
                raise ProfileError(f"fitted_on: must be a table, got {type(self.fitted_on).__name__}")
            try:
                object.__setattr__(self, "fitted_on", plain_provenance(self.fitted_on, "fitted_on"))
            except BadValue as exc:
                raise ProfileError(str(exc)) from None

    # --- reading values -------------------------------------------------------------------------
    def get(self, name: str) -> float | np.ndarray:
        """A size-1 parameter as a float, a per-joint one as a new (7,) array."""
        for key, value in self.values:
            if key == name:
                return np.array(value) if isinstance(value, tuple) else value
        raise ProfileError(f"parameters.{name}: unknown parameter (known: {', '.join(PARAMETERS)})")

    def replace(self, **values: Any) -> RobotProfile:
        """A copy with some parameters changed, validated: ``p.replace(speed_scale=0.98)``."""
        unknown = [k for k in values if k not in PARAMETERS]
        if unknown:
            raise ProfileError(f"parameters.{unknown[0]}: unknown parameter (known: {', '.join(PARAMETERS)})")
        merged = {k: values.get(k, v) for k, v in self.values}
        return RobotProfile(self.name, self.robot, tuple(merged.items()), self.fitted_on, self.description)

    # --- flat vectors for optimisers --------------------------------------------------------------
    def vector(self, names: Sequence[str]) -> np.ndarray:
        """The values of ``names`` as one flat array. A name is a parameter ("joint_damping_nms_per_rad":
        all its elements) or one element, "joint_frictionloss_nm[2]" (0-based: [2] is joint3)."""
        parts = []
        for name, index in parse_elements(names):
            value = np.atleast_1d(self.get(name))
            parts.append(value if index is None else value[index:index + 1])
        return np.concatenate(parts) if parts else np.zeros(0)

    def with_vector(self, names: Sequence[str], x: Sequence[float]) -> RobotProfile:
        """The inverse of ``vector``: a copy with those elements set from ``x`` (validated)."""
        x = np.asarray(x, dtype=np.float64).ravel()
        sizes = [PARAMETERS[n].size if i is None else 1 for n, i in parse_elements(names)]
        if len(x) != sum(sizes):
            raise ProfileError(f"with_vector: {len(x)} values for {sum(sizes)} elements of {list(names)}")
        current = {k: np.atleast_1d(np.array(v, dtype=np.float64)) for k, v in self.values}
        changed: dict[str, np.ndarray] = {}
        offset = 0
        for (name, index), size in zip(parse_elements(names), sizes):
            target = changed.setdefault(name, current[name].copy())
            if index is None:
                target[:] = x[offset:offset + size]
            else:
                target[index] = x[offset]
            offset += size
        return self.replace(**{k: (v if PARAMETERS[k].size > 1 else float(v[0])) for k, v in changed.items()})

    # --- serialisation -------------------------------------------------------------------------
    def to_dict(self) -> dict:
        """The file's content as JSON-compatible types (what a recording header carries)."""
        d: dict[str, Any] = {"format": PROFILE_FORMAT, "name": self.name, "robot": self.robot}
        if self.description:
            d["description"] = self.description
        d["parameters"] = {k: {"value": list(v) if isinstance(v, tuple) else v, "unit": PARAMETERS[k].unit}
                           for k, v in self.values if not _at_neutral(k, v)}
        if self.fitted_on is not None:
            d["fitted_on"] = json.loads(json.dumps(self.fitted_on))  # a deep copy
        return d

    @classmethod
    def from_dict(cls, d: Mapping, path: str | Path | None = None) -> RobotProfile:
        """Read ``to_dict``'s form (or a parsed TOML document), with the same checks as a file."""
        return _from_mapping(d, path)

    def to_toml(self) -> str:
        d = self.to_dict()
        head = {k: d[k] for k in ("format", "name", "robot", "description") if k in d}
        lines = [f"# PhyPush robot profile ({PROFILE_FORMAT}); the units are checked when it is read.",
                 tomli_w.dumps(head).rstrip("\n")]
        for name, entry in d["parameters"].items():
            # one line per vector (tomli_w would spread 7 numbers over 9 lines); repr() of a finite
            # float is valid TOML and reads back bit-identically
            value = entry["value"]
            text = f"[{', '.join(map(repr, value))}]" if isinstance(value, list) else repr(value)
            lines += ["", f"[parameters.{name}]", f"value = {text}", f"unit = {json.dumps(entry['unit'])}"]
        if "fitted_on" in d:
            lines += ["", tomli_w.dumps({"fitted_on": d["fitted_on"]}).rstrip("\n")]
        return "\n".join(lines) + "\n"

    def content_id(self) -> str:
        """16 hex digits of the SHA-256 of the canonical JSON of ``to_dict`` (name and provenance
        included): the same document gives the same id on every machine."""
        canonical = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"), ensure_ascii=True)
        return hashlib.sha256(canonical.encode()).hexdigest()[:16]


def _at_neutral(name: str, value) -> bool:
    neutral = PARAMETERS[name].neutral
    return neutral is not None and all(v == neutral for v in (value if isinstance(value, tuple) else (value,)))


def _from_mapping(doc: Mapping, path: str | Path | None) -> RobotProfile:
    def fail(key: str, message: str) -> ProfileError:
        return ProfileError(f"{key}: {message}".replace("\n", " "), path=path)

    check_document_header(doc, keys=_TOP_KEYS, format_name=PROFILE_FORMAT, kind="a profile", fail=fail)
    for key in ("name", "robot"):
        if not isinstance(doc.get(key), str):
            raise fail(key, f"missing or not a string ({doc.get(key)!r})")
    params = doc.get("parameters")
    if not isinstance(params, Mapping):
        raise fail("parameters", "missing, or not a table of [parameters.NAME] tables")
    values = {}
    for name, entry in params.items():
        key = f"parameters.{name}"
        spec = PARAMETERS.get(name)
        if spec is None:
            raise fail(key, f"unknown parameter (known: {', '.join(PARAMETERS)})")
        if not isinstance(entry, Mapping):
            raise fail(key, "expected a table with value and unit")
        extra = [k for k in entry if k not in _PARAMETER_KEYS]
        if extra:
            raise fail(f"{key}.{extra[0]}", "unknown key (a parameter has value and unit)")
        if "unit" not in entry or "value" not in entry:
            raise fail(key, "needs both value and unit")
        if entry["unit"] != spec.unit:
            raise fail(f"{key}.unit", f"{entry['unit']!r}, but this parameter is in {spec.unit!r}")
        try:
            values[name] = normalise_value(spec, entry["value"])
        except BadValue as exc:
            raise fail(f"{key}.value", str(exc)) from None
    missing = [k for k in PARAMETERS if k not in values and PARAMETERS[k].neutral is None]
    if missing:
        raise fail(f"parameters.{missing[0]}", f"missing (a {PROFILE_FORMAT} profile gives every parameter)")
    try:
        return RobotProfile(name=doc["name"], robot=doc["robot"], values=tuple(values.items()),
                            fitted_on=doc.get("fitted_on"), description=doc.get("description", ""))
    except ProfileError as exc:  # name, robot, description, fitted_on, AR stationarity
        raise ProfileError(str(exc), path=path) from None


def parse_profile(text: str, path: str | Path | None = None) -> RobotProfile:
    """A profile from TOML text; ``path`` only names the source in errors."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ProfileError(f"not valid TOML: {exc}".replace("\n", " "), path=path) from None
    return _from_mapping(doc, path)


def load_profile(path: str | Path) -> RobotProfile:
    path = Path(path)
    text = read_text_capped(path, MIB, what="the profile", error=ProfileError)  # a profile is ~2 kB
    return parse_profile(text, path)


@functools.cache
def default_profile() -> RobotProfile:
    """The shipped Franka Panda profile (``robot/profiles/franka_panda.toml``), read once."""
    return load_profile(DEFAULT_PROFILE_PATH)


def save_profile(profile: RobotProfile, path: str | Path) -> Path:
    """Write ``profile`` as TOML: a unique temp file beside ``path``, then os.replace (a reader
    never sees half a file, two writers never share a temp file)."""
    path = Path(path)
    text = profile.to_toml()
    while True:
        tmp = path.with_name(f"{path.name}.{secrets.token_hex(6)}.tmp")
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
            break
        except FileExistsError:
            continue
        except OSError as exc:
            raise ProfileError(f"cannot write the profile: {exc}", path=path) from None
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        os.replace(tmp, path)
    except OSError as exc:
        raise ProfileError(f"cannot write the profile: {exc}", path=path) from None
    finally:
        tmp.unlink(missing_ok=True)
    return path
