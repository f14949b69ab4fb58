"""Read a PhyPush LeRobot v3 export back into PhyPush recordings (then ``convert`` as usual).

>>> report = import_lerobot("exports/sim-lerobot", "recordings/from-lerobot")

One MCAP recording per original recording (the ``recording`` episode column), one push per
episode. Labels, push metadata and the CONTACT event come from the episode rows (full float64
precision); the signals come from the frames (float32, as LeRobot stores them) and are laid back
along the push direction: EE velocity, its command and displacement, and the simulator's object
signals when the export has them. What a LeRobot export does not keep is not invented: joint
states, orientations and the object pose are left out (identity / zero), and the friction force
is put back as a vector opposing the push, with its recorded magnitude.

The folder is untrusted input: only files named by the LeRobot layout templates are read, every
file is a regular file inside the folder, and a damaged table ends in one DatasetError line.
"""
from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
import polars as pl
import pyarrow as pa
import pyarrow.parquet as pq

from phypush_data.dataset.paths import confined_file
from phypush_data.errors import DatasetError, InputError
from phypush_data.export import lerobot_layout as L

_READ_ERRORS = (pa.ArrowException, OSError, pl.exceptions.PolarsError, ValueError, KeyError, TypeError)


@dataclass
class ImportReport:
    source: Path
    out: Path
    recordings: list[Path] = field(default_factory=list)
    pushes: int = 0
    frames: int = 0

    def to_dict(self) -> dict[str, Any]:
        return {"source": str(self.source), "out": str(self.out), "recordings": [str(p) for p in self.recordings],
                "pushes": self.pushes, "frames": self.frames}


def _json(root: Path, rel: str) -> dict[str, Any]:
    path = confined_file(root, rel, where=rel)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DatasetError(f"cannot read {rel} ({type(exc).__name__}: {exc})", path=root) from None
    if not isinstance(doc, dict):
        raise DatasetError(f"{rel} is not a JSON object", path=root)
    return doc


def _table(root: Path, rel: str, columns: list[str] | None = None) -> pl.DataFrame:
    path = confined_file(root, rel, where=rel)
    try:
        return pl.from_arrow(pq.read_table(path, columns=columns))
    except _READ_ERRORS as exc:
        first = " ".join(str(exc).split())[:200]
        raise DatasetError(f"cannot read {rel} ({type(exc).__name__}: {first})", path=root) from None


def read_export(root: str | Path) -> tuple[dict[str, Any], dict[str, Any], pl.DataFrame]:
    """(info.json, phypush.json, episodes table) of a PhyPush LeRobot export."""
    root = Path(root)
    if not root.is_dir():
        raise InputError("no such LeRobot dataset folder", path=root)
    if not (root / L.INFO_PATH).is_file():
        raise DatasetError(f"not a LeRobot dataset: {L.INFO_PATH} is missing", path=root)
    info = _json(root, L.INFO_PATH)
    if "codebase_version" not in info:
        raise DatasetError("not a LeRobot dataset (info.json has no codebase_version)", path=root / L.INFO_PATH)
    if not str(info["codebase_version"]).startswith("v3"):
        raise DatasetError(f"LeRobot codebase_version {info.get('codebase_version')!r}: this reads v3.x only",
                           path=root / L.INFO_PATH)
    if not (root / L.PHYPUSH_PATH).is_file():
        raise DatasetError(f"a LeRobot dataset, but not a PhyPush export ({L.PHYPUSH_PATH} is missing)", path=root,
                           hint="only folders written by `phypush-data export lerobot` can be imported")
    meta = _json(root, L.PHYPUSH_PATH)
    if meta.get("format") != L.EXPORT_FORMAT or meta.get("format_version") != L.EXPORT_VERSION:
        raise DatasetError(f"{L.PHYPUSH_PATH} is not a {L.EXPORT_FORMAT} v{L.EXPORT_VERSION} description", path=root)
    parts, k = [], 0
    while True:  # files are numbered without gaps: read until the first missing one
        chunk, file = L.chunk_file(k)
        rel = L.EPISODES_PATH.format(chunk_index=chunk, file_index=file)
        if not (root / rel).exists():
            break
        parts.append(_table(root, rel))
        k += 1
    if not parts:
        raise DatasetError("has no episode table (meta/episodes/chunk-000/file-000.parquet)", path=root)
    episodes = pl.concat(parts, how="diagonal_relaxed").sort("episode_index")
    need = {"episode_index", "length", "data/chunk_index", "data/file_index", "push_id", "source", "direction"}
    if need - set(episodes.columns):
        raise DatasetError(f"episode table lacks {sorted(need - set(episodes.columns))}", path=root)
    total = info.get("total_episodes")
    if total is not None and total != episodes.height:
        raise DatasetError(f"info.json says {total} episodes, the episode table has {episodes.height}", path=root)
    return info, meta, episodes


def _frames(root: Path, episodes: pl.DataFrame, keys: list[str]) -> dict[int, pl.DataFrame]:
    """Frames per episode_index, read file by file."""
    out: dict[int, pl.DataFrame] = {}
    files = episodes.select("data/chunk_index", "data/file_index").unique().sort("data/chunk_index", "data/file_index")
    for chunk, file in files.iter_rows():
        if not (isinstance(chunk, int) and isinstance(file, int) and chunk >= 0 and file >= 0):
            raise DatasetError(f"bad data file index ({chunk!r}, {file!r}) in the episode table", path=root)
        rel = L.DATA_PATH.format(chunk_index=chunk, file_index=file)
        frames = _table(root, rel, ["episode_index", "frame_index", "timestamp", *keys])
        for (ep,), part in frames.sort("episode_index", "frame_index").group_by("episode_index", maintain_order=True):
            out[int(ep)] = part
    return out


def _safe_name(name: Any, fallback: str) -> str:
    stem = re.sub(r"[^A-Za-z0-9._-]+", "_", Path(str(name or fallback)).name).strip("._") or fallback
    return stem if stem.endswith(".mcap") else f"{stem}.mcap"


def import_lerobot(source: str | Path, out: str | Path, *, overwrite: bool = False,
                   progress: Callable[[int], None] | None = None) -> ImportReport:
    """Write the pushes of the export at ``source`` as recordings into the folder ``out``."""
    from phypush_data.recording import Recorder

    root = Path(source)
    info, meta, episodes = read_export(root)
    keys = [k for k in meta.get("features", {}) if k in info.get("features", {}) and
            not meta["features"][k].get("per_episode")]
    signal_of = {c: (k, i) for k in keys for i, c in enumerate(meta["features"][k]["columns"])}
    frames = _frames(root, episodes, keys)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    report = ImportReport(source=root, out=out)
    group_cols = [c for c in ("recording", "lab", "source", "robot", "controller", "sample_rate_hz")
                  if c in episodes.columns]
    for n_group, (key, group) in enumerate(episodes.group_by(group_cols, maintain_order=True)):
        first = group.row(0, named=True)
        name = _safe_name(first.get("recording"), f"lerobot-{n_group:03d}")
        if len(group_cols) > 1 and any(p.name == name for p in report.recordings):
            name = name[:-5] + f"-{n_group:03d}.mcap"
        final = out / name
        if final.exists() and not overwrite:
            raise InputError("refusing to overwrite an existing recording", path=final, hint="pass --overwrite")
        tmp = out / f".{name}.tmp-{os.getpid()}"
        try:
            with Recorder(tmp, _checked(root, "its session", lambda: _session(first, info)), overwrite=True) as rec:
                for row in group.iter_rows(named=True):
                    ep = int(row["episode_index"])
                    if ep not in frames or frames[ep].height != row["length"]:
                        raise DatasetError(f"episode {ep} has {frames[ep].height if ep in frames else 0} frames in "
                                           f"its data file, its episode row says {row['length']}", path=root)
                    _checked(root, f"episode {ep}", lambda: _write_push(rec, row, frames[ep], signal_of))
                    report.pushes += 1
                    report.frames += frames[ep].height
            os.replace(tmp, final)
        finally:
            tmp.unlink(missing_ok=True)
        report.recordings.append(final)
        if progress:
            progress(group.height)
    return report


def _checked(root: Path, what: str, build: Callable[[], Any]) -> Any:
    """``build()``, with a malformed value of the (untrusted) export as one DatasetError line."""
    try:
        return build()
    except (ValueError, TypeError, KeyError, IndexError) as exc:
        raise DatasetError(f"{what}: malformed metadata ({type(exc).__name__}: {exc})", path=root) from None


def _session(row: dict[str, Any], info: dict[str, Any]):
    from phypush_data.records import SessionInfo, Source

    rate = row.get("sample_rate_hz") or info.get("fps")
    return SessionInfo(robot_model=str(row.get("robot") or info.get("robot_type") or "unknown"),
                       controller=str(row.get("controller") or "unknown"), sample_rate_hz=float(rate),
                       source=Source(str(row["source"])), lab=str(row.get("lab") or ""),
                       settings={"imported_from": "lerobot", "codebase_version": str(info.get("codebase_version"))})


def _labels(row: dict[str, Any]):
    from phypush_data.records import InclineMeasurement, Labels, MassSource, MuSource

    mass_source = MassSource(row.get("mass_source") or ("unknown" if row.get("mass_kg") is None else "simulation"))
    mu_source = MuSource(row.get("mu_source") or ("unknown" if row.get("mu") is None else "simulation"))
    incline = None
    if row.get("mu_incline_theta_deg") is not None and row.get("mu_incline_times_s"):
        incline = InclineMeasurement(float(row["mu_incline_theta_deg"]), float(row["mu_incline_distance_m"]),
                                     tuple(float(t) for t in row["mu_incline_times_s"]))
    return Labels(None if mass_source is MassSource.UNKNOWN else float(row["mass_kg"]), mass_source,
                  None if mu_source is MuSource.UNKNOWN else float(row["mu"]), mu_source, incline)


def _column(frames: pl.DataFrame, signal_of: dict[str, tuple[str, int]], name: str) -> np.ndarray | None:
    if name not in signal_of:
        return None
    key, dim = signal_of[name]
    col = frames[key]
    values = col.arr.get(dim) if isinstance(col.dtype, pl.Array) else col
    return values.cast(pl.Float64).to_numpy()


def _write_push(rec, row: dict[str, Any], frames: pl.DataFrame, signal_of: dict[str, tuple[str, int]]) -> None:
    from phypush_data.records import (EndEffectorSamples, EventKind, ObjectGeometry, ObjectTruthSamples, PushEvent,
                                      PushHeader)

    n = frames.height
    d = np.asarray(row["direction"], dtype=np.float64)
    if d.shape != (3,) or not np.isfinite(d).all():
        raise ValueError(f"direction {row['direction']!r} is not a 3-vector")
    t0 = int(row.get("t_start_ns") or 0)
    t_ns = t0 + np.round(frames["timestamp"].cast(pl.Float64).to_numpy() * 1e9).astype(np.int64)
    cols = {c: _column(frames, signal_of, c) for c in signal_of}
    zeros = np.zeros((n, 3))
    v = cols.get("v_ee_mps")
    if v is None:
        raise DatasetError(f"episode {row['episode_index']} has no EE velocity (observation.state)")
    v_cmd = cols.get("v_ee_cmd_mps")
    x = cols.get("x_ee_m")
    ee = EndEffectorSamples(
        t_ns=t_ns, position_m=np.outer(x if x is not None else np.zeros(n), d),
        orientation_xyzw=np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)), linear_velocity_mps=np.outer(v, d),
        angular_velocity_radps=zeros,
        cmd_linear_velocity_mps=np.outer(v_cmd if v_cmd is not None else np.full(n, row["commanded_speed_mps"]), d),
        cmd_angular_velocity_radps=zeros)
    size = tuple(float(s) for s in (row.get("object_size_m") or ()))
    header = PushHeader(push_id=int(row["push_id"]), object_id=str(row.get("object") or "object"),
                        geometry=ObjectGeometry(str(row.get("object_shape") or "box"), size),
                        surface_id=str(row.get("surface") or "surface"),
                        commanded_speed_mps=float(row.get("commanded_speed_mps") or 0.0),
                        direction=(float(d[0]), float(d[1]), float(d[2])), labels=_labels(row),
                        seed=None if row.get("seed") is None else int(row["seed"]))
    truth = None
    if all(cols.get(c) is not None for c in ("v_obj_mps", "a_obj_mps2", "f_push_n", "f_fric_n", "f_norm_n",
                                             "f_net_n")):
        truth = ObjectTruthSamples(
            t_ns=t_ns, position_m=zeros, orientation_xyzw=np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)),
            linear_velocity_mps=np.outer(cols["v_obj_mps"], d), angular_velocity_radps=zeros,
            com_acceleration_mps2=np.outer(cols["a_obj_mps2"], d), push_force_n=np.outer(cols["f_push_n"], d),
            friction_force_n=np.outer(-cols["f_fric_n"], d), normal_force_n=cols["f_norm_n"],
            net_force_n=np.outer(cols["f_net_n"], d))
    with rec.push(header, t_start_ns=int(t_ns[0]) if n else t0) as push:
        contact = row.get("contact_event_index")
        if contact is not None and 0 <= int(contact) < n:
            push.add_event(PushEvent(int(t_ns[int(contact)]), EventKind.CONTACT, sample_index=int(contact)))
        push.add_ee(ee)
        if truth is not None:
            push.add_truth(truth)
        for flag in row.get("quality_flags") or ():
            push.add_quality_flag(str(flag))
        if row.get("status") == "failed":
            push.fail(str(row.get("failure_reason") or "failed"))
