"""Domain randomization as data: per-push ranges over a robot profile, the object's size and the
sensor noise, in a versioned TOML file (``phypush-randomization/1``).

    format = "phypush-randomization/1"
    name = "my_randomization"
    description = "..."                       # optional
    sensor_noise = true                       # add the profile's AR(2) noise to the measured EE velocity
    [parameters.joint_damping_nms_per_rad]    # a profile parameter (PARAMETERS), not the cube pose
    scale = [0.75, 1.25]                      # × the profile's value; or range = [lo, hi] in its unit
    unit = "1"                                # "1" for scale, the parameter's own unit for range
    distribution = "uniform"                  # optional: "uniform" (default) or "log-uniform"
    joints = "independent"                    # optional, vectors only: one draw per joint, or "shared"
    [object.cube_edge_m]                      # the cube's edge (it stays a cube)
    range = [0.14, 0.16]
    unit = "m"

A vector parameter's lo and hi may each be one number (every joint) or a list of 7. Every value a
push can draw must lie inside the parameter's valid range, which for ``scale`` depends on the
profile: ``check`` tests that when the profile is known. Bad input (an unknown key, a unit that
differs, an empty or inverted range, a range outside the parameter's bounds, the cube pose) is one
``RandomizationError`` line naming the file and the key.

Draws are a pure function of (seed, push id): each entry draws from its own generator,
SeedSequence([seed, push_id, RANDOMIZATION_STREAM, crc32(entry name)]), so a push's values do
not depend on the batch, the worker count or which other entries the file has; the labels'
generator (SeedSequence([seed, push_id])) is untouched, so a randomized run has the labels of
a plain one. The sensor noise has its own stream (NOISE_STREAM) for the same reason.

numpy and the standard library only (no MuJoCo).
"""
from __future__ import annotations

import hashlib
import json
import math
import tomllib
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from phypush_data.bounded import MIB, read_text_capped
from phypush_data.errors import InputError, PhyPushError
from phypush_data.robot.parameters import PARAMETERS, ParameterSpec, check_document_header
from phypush_data.robot.profile import PROFILES_DIR, RobotProfile

RANDOMIZATION_FORMAT = "phypush-randomization/1"
DEFAULT_RANDOMIZATION_PATH = PROFILES_DIR / "franka_panda_randomize.toml"
# Fixed stream tags appended to (seed, push_id): "RAND" and "NOIS" in ASCII.
RANDOMIZATION_STREAM = 0x52414E44
NOISE_STREAM = 0x4E4F4953

# Randomizable quantities that are not profile parameters: the object's size. The pad (4 cm tall,
# 3.5 cm above the table) must hit the face well below its top edge, and a 10 cm cube at μ = 0.7
# tips only above a push height of a / 2μ = 7 cm.
OBJECT_QUANTITIES: dict[str, ParameterSpec] = {
    "cube_edge_m": ParameterSpec("cube_edge_m", "m", 1, 0.10, 0.20,
                                 "edge of the cube (mass, inertia and resting height follow it; its centre "
                                 "stays at the profile's, so the near face and the contact time move)", "object"),
}
# Profile parameters a per-push draw cannot apply inside one compiled batch.
NOT_RANDOMIZABLE = {
    "cube_center_x_m": "it moves the cube and the push start, which needs a recompiled model and a new start pose",
    "cube_center_y_m": "it moves the cube and the push start, which needs a recompiled model and a new start pose",
    "joint_stiffness_nm_per_rad": "an elastic joint is an extra hinge of the compiled model",
    "joint_elastic_damping_nms_per_rad": "it belongs to an elastic joint's extra hinge of the compiled model",
}
_NOISE_MODEL = ("noise_sigma_mps", "noise_ar1", "noise_ar2")
_TOP_KEYS = ("format", "name", "description", "sensor_noise", "parameters", "object")
_ENTRY_KEYS = ("range", "scale", "unit", "distribution", "joints")
DISTRIBUTIONS = ("uniform", "log-uniform")
JOINT_MODES = ("independent", "shared")


class RandomizationError(InputError):
    """A randomization file that cannot be read, or a range that does not fit its quantity."""


@dataclass(frozen=True)
class RangeSpec:
    """One randomized quantity: ``lo``/``hi`` per element, absolute (``kind`` "range", in the
    quantity's unit) or factors of the profile's value (``kind`` "scale")."""

    name: str
    kind: str  # "range" | "scale"
    lo: tuple[float, ...]
    hi: tuple[float, ...]
    distribution: str = "uniform"
    joints: str = "independent"

    @property
    def spec(self) -> ParameterSpec:
        return PARAMETERS.get(self.name) or OBJECT_QUANTITIES[self.name]

    @property
    def section(self) -> str:
        return "object" if self.name in OBJECT_QUANTITIES else "parameters"

    def to_dict(self) -> dict:
        size = self.spec.size
        lo = self.lo[0] if size == 1 else list(self.lo)
        hi = self.hi[0] if size == 1 else list(self.hi)
        d = {self.kind: [lo, hi], "unit": self.spec.unit if self.kind == "range" else "1",
             "distribution": self.distribution}
        if size > 1:
            d["joints"] = self.joints
        return d

    def sample(self, rng: np.random.Generator) -> np.ndarray:
        """One draw (size,) of the value (range) or the factor (scale)."""
        lo, hi = np.array(self.lo), np.array(self.hi)
        u = rng.random(len(lo)) if self.joints == "independent" else np.full(len(lo), rng.random())
        if self.distribution == "log-uniform":
            x = np.exp(np.log(lo) + (np.log(hi) - np.log(lo)) * u)
        else:
            x = lo + (hi - lo) * u
        return np.clip(x, lo, hi)  # a rounding of lo + (hi − lo)·u may pass hi by one ulp


@dataclass(frozen=True)
class Draw:
    """What one push drew: its effective profile, the cube edge and the noise stream."""

    profile: RobotProfile  # the config's profile with the drawn parameters written in
    cube_edge_m: float | None  # None: the scene's cube
    noise_entropy: tuple[int, ...] | None  # SeedSequence entropy of the sensor noise; None: no noise
    # (name or name[i], value, unit) of every drawn element, then, with sensor noise, the noise
    # model's parameters that were not drawn (so a push's header shows what noise it carries)
    values: tuple[tuple[str, float, str], ...]


@dataclass(frozen=True)
class Randomization:
    name: str
    ranges: tuple[RangeSpec, ...]  # canonical order: PARAMETERS order, then OBJECT_QUANTITIES
    sensor_noise: bool = True
    description: str = ""
    origin: str = field(default="", compare=False, hash=False)  # the file it came from (messages only)

    def get(self, name: str) -> RangeSpec | None:
        return next((r for r in self.ranges if r.name == name), None)

    def _fail(self, message: str) -> RandomizationError:
        return RandomizationError(message, path=self.origin or None)

    def check(self, profile: RobotProfile, *, cube_edge_m: float, has_arm: bool = True) -> None:
        """Refuse a range whose draws can leave the parameter's valid range for ``profile`` (the
        scale entries), non-stationary AR(2) draws, and arm parameters in a scene without an arm."""
        for r in self.ranges:
            spec = r.spec
            key = f"{r.section}.{r.name}"
            if not has_arm and spec.group == "arm":
                raise self._fail(f"{key}: this scene has no arm (the slider), so it cannot be randomized")
            if r.kind != "scale":
                continue
            base = np.atleast_1d(cube_edge_m if r.name in OBJECT_QUANTITIES else profile.get(r.name))
            lo, hi = base * np.array(r.lo), base * np.array(r.hi)
            for i in range(len(base)):
                if lo[i] < spec.lo or hi[i] > spec.hi:
                    where = f" (element {i})" if spec.size > 1 else ""
                    raise self._fail(f"{key}.scale: {r.lo[i]:g}..{r.hi[i]:g} × {base[i]:g} gives "
                                     f"{lo[i]:g}..{hi[i]:g} {spec.unit}, outside [{spec.lo:g}, {spec.hi:g}]{where}")
        corners1 = self._corners("noise_ar1", profile)
        corners2 = self._corners("noise_ar2", profile)
        # the stationary region is a triangle (convex): the box is inside when its corners are
        for p1 in corners1:
            for p2 in corners2:
                if not (p1 + p2 < 1 and p2 - p1 < 1 and abs(p2) < 1):
                    raise self._fail(f"parameters.noise_ar1/noise_ar2: the draws reach the AR(2) coefficients "
                                     f"{p1:g}, {p2:g}, which are not stationary (need phi1 + phi2 < 1, "
                                     "phi2 - phi1 < 1, |phi2| < 1)")

    def _corners(self, name: str, profile: RobotProfile) -> tuple[float, ...]:
        value = float(profile.get(name))
        r = self.get(name)
        if r is None:
            return (value,)
        return (r.lo[0], r.hi[0]) if r.kind == "range" else (value * r.lo[0], value * r.hi[0])

    def draw(self, profile: RobotProfile, seed: int, push_id: int, *, cube_edge_m: float) -> Draw:
        """The values of push ``push_id`` (see the module doc for the streams)."""
        drawn: dict[str, Any] = {}
        edge = None
        flat: list[tuple[str, float, str]] = []
        for r in self.ranges:
            rng = np.random.default_rng(np.random.SeedSequence(
                [int(seed), int(push_id), RANDOMIZATION_STREAM, zlib.crc32(r.name.encode())]))
            x = r.sample(rng)
            if r.kind == "scale":
                x = x * np.atleast_1d(cube_edge_m if r.name in OBJECT_QUANTITIES else profile.get(r.name))
            spec = r.spec
            x = np.clip(x, spec.lo, spec.hi)  # the checked bounds, against a last-bit overshoot
            if r.name in OBJECT_QUANTITIES:
                edge = float(x[0])
            else:
                drawn[r.name] = float(x[0]) if spec.size == 1 else tuple(float(v) for v in x)
            labels = [r.name] if spec.size == 1 else [f"{r.name}[{i}]" for i in range(spec.size)]
            flat += [(label, float(v), spec.unit) for label, v in zip(labels, x)]
        noise = (int(seed), int(push_id), NOISE_STREAM) if self.sensor_noise else None
        if noise is not None:  # the noise model applied, so a header says that noise is on and how much
            flat += [(k, float(profile.get(k)), PARAMETERS[k].unit) for k in _NOISE_MODEL if k not in drawn]
        return Draw(profile=profile.replace(**drawn) if drawn else profile, cube_edge_m=edge,
                    noise_entropy=noise, values=tuple(flat))

    def bounds(self, name: str, base: float) -> tuple[float, float]:
        """(smallest, largest) value a size-1 quantity can take; ``base``: its unrandomized value."""
        r = self.get(name)
        if r is None:
            return base, base
        return (r.lo[0], r.hi[0]) if r.kind == "range" else (base * r.lo[0], base * r.hi[0])

    # -- serialisation ---------------------------------------------------------------------------
    def to_dict(self) -> dict:
        d: dict[str, Any] = {"format": RANDOMIZATION_FORMAT, "name": self.name}
        if self.description:
            d["description"] = self.description
        d["sensor_noise"] = self.sensor_noise
        for section in ("parameters", "object"):
            entries = {r.name: r.to_dict() for r in self.ranges if r.section == section}
            if entries:
                d[section] = entries
        return d

    @classmethod
    def from_dict(cls, d: Mapping, path: str | Path | None = None) -> Randomization:
        return _from_mapping(d, path)

    def content_id(self) -> str:
        """16 hex digits of the SHA-256 of the canonical JSON of ``to_dict``."""
        canonical = json.dumps(self.to_dict(), sort_keys=True, separators=(",", ":"), ensure_ascii=True)
        return hashlib.sha256(canonical.encode()).hexdigest()[:16]


def _number(x: Any, key: str, fail) -> float:
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        raise fail(key, f"expected a number, got {type(x).__name__} {x!r}")
    if not math.isfinite(x):
        raise fail(key, f"{x} is not a finite number")
    return float(x)


def _bound(raw: Any, spec: ParameterSpec, key: str, fail) -> tuple[float, ...]:
    if isinstance(raw, list):
        if spec.size == 1:
            raise fail(key, f"expected one number, got a list of {len(raw)}")
        if len(raw) != spec.size:
            raise fail(key, f"expected one number or {spec.size} (one per joint), got {len(raw)}")
        return tuple(_number(x, key, fail) for x in raw)
    return (_number(raw, key, fail),) * spec.size


def _entry(name: str, entry: Any, section: str, fail) -> RangeSpec:
    key = f"{section}.{name}"
    known = PARAMETERS if section == "parameters" else OBJECT_QUANTITIES
    if name in NOT_RANDOMIZABLE and section == "parameters":
        raise fail(key, f"cannot be randomized: {NOT_RANDOMIZABLE[name]} (set it in the profile instead)")
    spec = known.get(name)
    if spec is None:
        raise fail(key, f"unknown {'parameter' if section == 'parameters' else 'quantity'} "
                        f"(randomizable: {', '.join(k for k in known if k not in NOT_RANDOMIZABLE)})")
    if not isinstance(entry, Mapping):
        raise fail(key, "expected a table with range or scale, and unit")
    extra = [k for k in entry if k not in _ENTRY_KEYS]
    if extra:
        raise fail(f"{key}.{extra[0]}", f"unknown key (an entry has {', '.join(_ENTRY_KEYS)})")
    kinds = [k for k in ("range", "scale") if k in entry]
    if len(kinds) != 1:
        raise fail(key, "needs exactly one of range = [lo, hi] (in the parameter's unit) or scale = [lo, hi] "
                        "(× the profile's value)")
    kind = kinds[0]
    unit = spec.unit if kind == "range" else "1"
    if "unit" not in entry:
        raise fail(f"{key}.unit", f"missing (this {kind} is in {unit!r})")
    if entry["unit"] != unit:
        raise fail(f"{key}.unit", f"{entry['unit']!r}, but this {kind} is in {unit!r}"
                   + (" (a scale is a dimensionless factor)" if kind == "scale" else ""))
    distribution = entry.get("distribution", "uniform")
    if distribution not in DISTRIBUTIONS:
        raise fail(f"{key}.distribution", f"{distribution!r} is not one of {', '.join(DISTRIBUTIONS)}")
    joints = entry.get("joints", "independent")
    if joints not in JOINT_MODES:
        raise fail(f"{key}.joints", f"{joints!r} is not one of {', '.join(JOINT_MODES)}")
    if "joints" in entry and spec.size == 1:
        raise fail(f"{key}.joints", "only a per-joint parameter has joints")
    raw = entry[kind]
    if not isinstance(raw, list) or len(raw) != 2:
        raise fail(f"{key}.{kind}", f"expected [lo, hi], got {raw!r}" if raw != [] else "empty range (expected [lo, hi])")
    lo, hi = (_bound(b, spec, f"{key}.{kind}", fail) for b in raw)
    for i, (a, b) in enumerate(zip(lo, hi)):
        where = f" (element {i})" if spec.size > 1 else ""
        if a > b:
            raise fail(f"{key}.{kind}", f"inverted range: lo {a:g} > hi {b:g}{where}")
        if a == b:
            raise fail(f"{key}.{kind}", f"empty range: lo = hi = {a:g}{where} (to fix a value, set it in the profile)")
        if kind == "range" and (a < spec.lo or b > spec.hi):
            raise fail(f"{key}.range", f"{a:g}..{b:g} {spec.unit} is outside the parameter's range "
                                       f"[{spec.lo:g}, {spec.hi:g}]{where}")
        if kind == "scale" and a < 0:
            raise fail(f"{key}.scale", f"a negative factor {a:g}{where}")
        if distribution == "log-uniform" and a <= 0:
            raise fail(f"{key}.{kind}", f"log-uniform needs lo > 0, got {a:g}{where}")
    return RangeSpec(name, kind, lo, hi, distribution, joints)


def _from_mapping(doc: Mapping, path: str | Path | None) -> Randomization:
    def fail(key: str, message: str) -> RandomizationError:
        return RandomizationError(f"{key}: {message}".replace("\n", " "), path=path)

    check_document_header(doc, keys=_TOP_KEYS, format_name=RANDOMIZATION_FORMAT, kind="a randomization file",
                          fail=fail)
    if not isinstance(doc.get("name"), str) or not doc["name"].strip():
        raise fail("name", f"missing or not a non-empty string ({doc.get('name')!r})")
    description = doc.get("description", "")
    if not isinstance(description, str):
        raise fail("description", f"must be a string, got {type(description).__name__}")
    noise = doc.get("sensor_noise", True)
    if not isinstance(noise, bool):
        raise fail("sensor_noise", f"must be true or false, got {noise!r}")
    entries: dict[str, RangeSpec] = {}
    for section in ("parameters", "object"):
        table = doc.get(section, {})
        if not isinstance(table, Mapping):
            raise fail(section, f"expected a table of [{section}.NAME] tables")
        for name, entry in table.items():
            entries[name] = _entry(name, entry, section, fail)
    if not entries and not noise:
        raise fail("document", "randomizes nothing (no parameters, no object, sensor_noise = false)")
    order = [*PARAMETERS, *OBJECT_QUANTITIES]
    ranges = tuple(entries[k] for k in order if k in entries)
    return Randomization(name=doc["name"], ranges=ranges, sensor_noise=noise, description=description,
                         origin=str(path) if path is not None else "")


def parse_randomization(text: str, path: str | Path | None = None) -> Randomization:
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise RandomizationError(f"not valid TOML: {exc}".replace("\n", " "), path=path) from None
    return _from_mapping(doc, path)


def load_randomization(path: str | Path) -> Randomization:
    """A randomization file; ``"default"`` names the shipped one (franka_panda_randomize.toml)."""
    path = DEFAULT_RANDOMIZATION_PATH if str(path) == "default" else Path(path)
    text = read_text_capped(path, MIB, what="the randomization file", error=RandomizationError)
    return parse_randomization(text, path)


@dataclass(frozen=True)
class SessionRobot:
    """The robot profile (and randomization) a recording's pushes were simulated with."""

    profile_name: str
    profile_id: str  # RobotProfile.content_id()
    profile_values: dict  # parameter → value (a list for per-joint ones), in PARAMETERS order
    randomization_name: str | None = None
    randomization_id: str | None = None
    sensor_noise: bool = False

    def to_dict(self) -> dict:
        d: dict[str, Any] = {"robot_profile": {"name": self.profile_name, "id": self.profile_id,
                                               "values": self.profile_values}}
        if self.randomization_name is not None:
            d["randomization"] = {"name": self.randomization_name, "id": self.randomization_id,
                                  "sensor_noise": self.sensor_noise}
        return d


def session_robot(settings: Mapping[str, str]) -> SessionRobot | None:
    """Read the profile that ``record sim`` stores by value in a session's settings["sim"]; None
    for a real session, a recording written before profiles, or settings this build cannot read
    (a file from elsewhere must not stop a conversion: its pushes get null profile columns)."""
    text = settings.get("sim") if isinstance(settings, Mapping) else None
    if not isinstance(text, str):
        return None
    try:
        push = json.loads(text)["generation"]["push"]
        if not isinstance(push, Mapping) or "profile" not in push:
            return None
        profile = RobotProfile.from_dict(push["profile"])
        values = {k: list(v) if isinstance(v, tuple) else v for k, v in profile.values}
        out = SessionRobot(profile.name, profile.content_id(), values)
        if push.get("randomization") is not None:
            r = Randomization.from_dict(push["randomization"])
            out = SessionRobot(profile.name, profile.content_id(), values, r.name, r.content_id(), r.sensor_noise)
        return out
    except (ValueError, TypeError, KeyError, PhyPushError):
        return None
