"""Labelled real pushes, grouped into conditions (one object, mass, surface, μ and speed each).

Inputs, each given on the command line:
- a folder in the published Franka layout (``ground_truth.csv`` + ``iterK_*.csv``): imported with
  ``phypush_data.real.franka_csv`` into a temporary recording, so the importer's checks and
  flags apply unchanged;
- a folder whose sub-folders are in that layout (e.g. ``real-franka/calibration``): each of them;
- a PhyPush recording (``.mcap``) or a folder of them: every complete push, grouped by its labels.

A calibration simulates each condition at exactly its labels, so a push without a mass or a μ
label is refused (one line, naming the file): the fit would have nothing to compare against.
"""
from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from phypush_data.errors import InputError
from phypush_data.recording import read_recording
from phypush_data.records import EventKind, PushRecord, PushStatus

CONTEXT_ONLY_FLAG = "context_only"  # franka_csv: only the 100-sample context was logged


@dataclass(frozen=True)
class RealPush:
    push_id: int
    velocity_mps: np.ndarray  # (n,) raw measured EE velocity along the push direction
    whole_push: bool  # False: a cut-out context only (no long steady segment for the noise fit)
    reference_start: int | None  # the source's own window start (REFERENCE_WINDOW event), if any


@dataclass(frozen=True)
class Condition:
    name: str
    object_id: str
    surface_id: str
    mass_kg: float
    mu: float
    speed_mps: float  # commanded
    geometry_m: tuple[float, ...]  # box edges of the object
    source: str  # the folder or recording(s) it came from
    pushes: tuple[RealPush, ...]

    @property
    def n_pushes(self) -> int:
        return len(self.pushes)

    def labels(self) -> dict:
        return {"mass_kg": self.mass_kg, "mu": self.mu, "speed_mps": self.speed_mps,
                "object": self.object_id, "surface": self.surface_id}


def _is_published_folder(path: Path) -> bool:
    return (path / "ground_truth.csv").exists() or any(path.glob("iter*_metadata.csv"))


def _velocity_along(push: PushRecord) -> np.ndarray:
    d = np.asarray(push.header.direction, dtype=np.float64)
    norm = float(np.linalg.norm(d))
    if not np.isfinite(norm) or norm == 0:
        raise InputError(f"push {push.header.push_id} has no push direction")
    return push.ee.linear_velocity_mps @ (d / norm)


def _condition_key(push: PushRecord) -> tuple:
    h = push.header
    return (h.object_id, h.surface_id, h.labels.mass_kg, h.labels.mu, h.commanded_speed_mps)


def _from_recording(path: Path, name: str | None, warnings: list[str]) -> list[Condition]:
    recording = read_recording(path)
    for problem in recording.integrity.problems:
        warnings.append(f"{path}: {problem}")
    groups: dict[tuple, list[PushRecord]] = {}
    for push in recording.pushes:
        if push.status is not PushStatus.OK:
            warnings.append(f"{path}: push {push.header.push_id} skipped "
                            f"({push.failure_reason or 'failed or incomplete'})")
            continue
        labels = push.header.labels
        if labels.mass_kg is None or labels.mu is None:
            missing = "mass" if labels.mass_kg is None else "μ"
            raise InputError(f"push {push.header.push_id} has no {missing} label (e.g. MU_GT None); calibrate "
                             "simulates each condition at its labels and needs both", path=path)
        groups.setdefault(_condition_key(push), []).append(push)
    if not groups:
        raise InputError("no complete labelled push to calibrate on", path=path)
    out = []
    for (obj, surface, mass, mu, speed), pushes in groups.items():
        geometry = pushes[0].header.geometry
        if geometry.shape != "box" or len(geometry.size_m) != 3:
            raise InputError(f"object {obj!r} is a {geometry.shape!r}: calibrate simulates a box and needs its "
                             "edges", path=path)
        real = []
        for p in pushes:
            ref = p.event(EventKind.REFERENCE_WINDOW)
            real.append(RealPush(int(p.header.push_id), _velocity_along(p),
                                 whole_push=CONTEXT_ONLY_FLAG not in p.quality_flags,
                                 reference_start=ref.sample_index if ref is not None and ref.sample_index >= 0
                                 else None))
        label = name if name and len(groups) == 1 else f"{obj}_{mass:g}kg_{surface}"
        out.append(Condition(label, obj, surface, float(mass), float(mu), float(speed),
                             tuple(float(x) for x in geometry.size_m), str(path), tuple(real)))
    return out


def _from_published(folder: Path, warnings: list[str]) -> list[Condition]:
    from phypush_data.real.franka_csv import import_folder

    with tempfile.TemporaryDirectory(prefix="phypush-calibrate-") as tmp:
        result = import_folder(folder, tmp)
        for s in result.skipped:
            warnings.append(f"{folder}: iter{s.iteration} skipped: {s.reason}")
        warnings.extend(f"{folder}: {w}" for w in result.warnings)
        if result.mu is None:
            raise InputError("MU_GT is None (μ not measured): calibrate simulates each condition at its "
                             "labels and needs μ", path=folder / "ground_truth.csv")
        if result.out is None:
            raise InputError("no push could be imported", path=folder)
        conditions = _from_recording(result.out, folder.name, warnings)
    return [Condition(c.name, c.object_id, c.surface_id, c.mass_kg, c.mu, c.speed_mps, c.geometry_m,
                      str(folder), c.pushes) for c in conditions]


def _expand(path: Path) -> list[tuple[str, Path]]:
    if path.is_file():
        if path.suffix != ".mcap":
            raise InputError("not a recording (.mcap) or a folder of real pushes", path=path)
        return [("recording", path)]
    if not path.is_dir():
        raise InputError("no such file or folder", path=path)
    if _is_published_folder(path):
        return [("published", path)]
    recordings = sorted(path.glob("*.mcap"))
    if recordings:
        return [("recording", p) for p in recordings]
    subfolders = [p for p in sorted(path.iterdir()) if p.is_dir() and _is_published_folder(p)]
    if subfolders:
        return [("published", p) for p in subfolders]
    raise InputError("neither a folder of real pushes (ground_truth.csv, iterK_*.csv), nor one of such folders, "
                     "nor a folder of .mcap recordings", path=path)


def load_conditions(paths, *, warnings: list[str] | None = None) -> list[Condition]:
    """Every condition of ``paths`` (see the module doc). Conditions with the same name from several
    inputs (e.g. one condition recorded in two files) are merged; ``warnings`` collects what was
    skipped."""
    warnings = [] if warnings is None else warnings
    if not paths:
        raise InputError("no real pushes given")
    merged: dict[str, Condition] = {}
    for path in paths:
        for kind, item in _expand(Path(path)):
            found = _from_published(item, warnings) if kind == "published" else _from_recording(item, None, warnings)
            for c in found:
                old = merged.get(c.name)
                if old is None:
                    merged[c.name] = c
                elif old.labels() != c.labels():
                    raise InputError(f"two conditions are named {c.name!r} with different labels "
                                     f"({old.source} and {c.source})")
                else:
                    merged[c.name] = Condition(c.name, c.object_id, c.surface_id, c.mass_kg, c.mu, c.speed_mps,
                                               c.geometry_m, f"{old.source}, {c.source}", old.pushes + c.pushes)
    return sorted(merged.values(), key=lambda c: (c.mass_kg, c.mu, c.name))
