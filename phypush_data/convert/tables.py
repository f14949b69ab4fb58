"""Pushes → Arrow tables: per-sample signals, the model window and the episode row.

Everything per sample is vectorised numpy; the only Python loops run over pushes.
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np
import pyarrow as pa

from phypush_data.convert.config import ConvertConfig
from phypush_data.window import WindowError, locate_window, smoothed_window
from phypush_data.dataset.format import (
    EPISODE_COLUMNS,
    ID_RULE_LEGACY,
    ID_RULE_STABLE,
    SAMPLE_COLUMNS,
    WINDOW_SIGNALS,
    arrow_schema,
    window_columns,
)
from phypush_data.records import EventKind, PushRecord, PushStatus, SessionInfo, Source
from phypush_data.robot.randomization import SessionRobot, session_robot

SAMPLES_SCHEMA = arrow_schema(SAMPLE_COLUMNS)
EPISODES_SCHEMA = arrow_schema(EPISODE_COLUMNS)
TRUTH_SIGNALS = ("v_obj_mps", "a_obj_mps2", "f_push_n", "f_fric_n", "f_norm_n", "f_net_n")
REPEAT_FRACTION_FLAG = 0.25  # more exact repeats of the velocity than this → "repeated_samples"


def windows_schema(length: int) -> pa.Schema:
    return arrow_schema(window_columns(length))


def episode_id(recording_sha256: str, push_id: int) -> str:
    """The id rule of formats 1.0/1.1 (``recording-sha256``), kept for appending to such datasets:
    any byte change of the file (software version, recovery) gives other ids."""
    return f"{recording_sha256[:16]}-{int(push_id):06d}"


ID_HASH_HEX = 16  # hex digits of the sha256 in a stable-1 id


def _canonical_hash(key: dict[str, Any]) -> str:
    text = json.dumps(key, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:ID_HASH_HEX]


def _sim_generation(settings: Any) -> dict[str, Any] | None:
    """The generation block ``record sim`` stores in settings["sim"], or None."""
    text = settings.get("sim") if isinstance(settings, dict) else None
    try:
        gen = json.loads(text)["generation"] if isinstance(text, str) else None
        return gen if isinstance(gen, dict) and isinstance(gen.get("push"), dict) else None
    except (ValueError, TypeError, KeyError):
        return None


def identity_key(session: SessionInfo, robot: SessionRobot | None, pushes: Sequence[PushRecord]
                 ) -> tuple[str, dict[str, Any]]:
    """What identifies a recording's pushes (rule ``stable-1``), apart from each push's own part
    (``_push_key``): an id prefix and a key whose canonical JSON is hashed.

    - ``sim``: a ``record sim`` session (settings["sim"] readable): the robot profile's content id,
      the randomization's content id (null without), the generation seed, scene, contact, the
      label ranges and the commanded speed. A push is a pure function of these and its push id,
      so shards, re-recordings and another lab's run of the same command share ids. The stored
      versions, shard number and push count are left out, and so is the push's part.
    - otherwise (``real``, and simulated or synthetic sessions logged another way): the lab, the
      robot, the session's start (first EE timestamp of the recording's earliest push, on the
      recording's clock) and the session settings (e.g. the importer's source folder, a backend's
      configuration), plus each push's header (``_push_key``). These are what the recorder wrote
      about the session, not the file's bytes: a new software version (which only changes the
      software_version field and the MCAP library string) or a ``doctor --recover`` (which keeps
      samples and headers) keep them. Notes, controller text and file names are left out.
    """
    gen = _sim_generation(session.settings)
    if session.source is Source.SIM and gen is not None:
        push = gen["push"]
        return "sim", {"rule": ID_RULE_STABLE, "kind": "sim", "seed": gen.get("seed"), "scene": push.get("scene"),
                       "contact": push.get("contact"), "mass_range_kg": push.get("mass_range_kg"),
                       "mu_range": push.get("mu_range"), "speed_mps": push.get("speed_mps"),
                       "robot_profile_id": robot.profile_id if robot else None,
                       "randomization_id": robot.randomization_id if robot else None}
    starts = [int(p.ee.t_ns[0]) for p in pushes if len(p.ee) > 0]
    settings = {str(k): str(v) for k, v in (session.settings or {}).items() if k != "sim"}  # "sim": versions
    return session.source.value, {"rule": ID_RULE_STABLE, "kind": "session", "lab": session.lab,
                                  "robot": session.robot_model, "start_ns": min(starts) if starts else None,
                                  "settings": settings}


def _push_key(push: PushRecord) -> dict[str, Any]:
    """A logged push's own part of the key: what its header says was pushed, and how."""
    h, labels = push.header, push.header.labels
    return {"push_id": int(h.push_id), "object": h.object_id, "surface": h.surface_id, "mass_kg": labels.mass_kg,
            "mu": labels.mu, "commanded_speed_mps": float(h.commanded_speed_mps), "seed": h.seed}


def stable_episode_ids(session: SessionInfo, robot: SessionRobot | None, pushes: Sequence[PushRecord]) -> list[str]:
    """``sim-<sha256(run key)[:16]>-<push_id:06d>`` for a ``record sim`` push (one hash per run);
    ``<source>-<sha256(session key + push key)[:16]>-<push_id:06d>`` for any other push."""
    prefix, key = identity_key(session, robot, pushes)
    if key["kind"] == "sim":
        digest = _canonical_hash(key)
        return [f"{prefix}-{digest}-{int(p.header.push_id):06d}" for p in pushes]
    return [f"{prefix}-{_canonical_hash({**key, 'push': _push_key(p)})}-{int(p.header.push_id):06d}" for p in pushes]


@dataclass
class PushTables:
    samples: pa.Table
    window: dict[str, Any] | None  # one windows row (numpy arrays), None when invalid
    episode: dict[str, Any]  # one episodes row (without domain, split and file placement)


@dataclass
class BatchTables:
    """Several pushes of one recording: one samples table (push after push) and per-push rows."""

    samples: pa.Table
    lengths: list[int]  # samples per push, in order: each push's row group is a slice of ``samples``
    windows: list[dict[str, Any]]
    episodes: list[dict[str, Any]]


def _unit(direction) -> np.ndarray | None:
    d = np.asarray(direction, dtype=np.float64)
    norm = float(np.linalg.norm(d)) if d.shape == (3,) else 0.0
    return d / norm if norm > 0 and np.isfinite(norm) else None


def _project(blocks: list, directions: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """Row-wise dot product of the concatenated (n, 3) blocks with each push's direction."""
    if not blocks:
        return np.empty(0)
    x = np.concatenate([np.asarray(b, dtype=np.float64) for b in blocks])
    return np.einsum("ij,ij->i", x, np.repeat(directions, lengths, axis=0))


def _truth_index(push: PushRecord) -> tuple[np.ndarray, np.ndarray]:
    """For each EE sample: the truth row with the same timestamp, and whether there is one."""
    t_ee = np.asarray(push.ee.t_ns, dtype=np.int64)
    t_tr = np.asarray(push.truth.t_ns, dtype=np.int64)
    if len(t_tr) == len(t_ee) and np.array_equal(t_tr, t_ee):
        return np.arange(len(t_ee)), np.ones(len(t_ee), dtype=bool)
    order = np.argsort(t_tr, kind="stable")
    idx = order[np.clip(np.searchsorted(t_tr[order], t_ee), 0, len(t_tr) - 1)]
    return idx, t_tr[idx] == t_ee


def _truth_signals(pushes: list[PushRecord], directions: np.ndarray, lengths: np.ndarray
                   ) -> tuple[dict[str, np.ndarray] | None, list[bool]]:
    """Truth signals on the EE sample times of every push (NaN where there is none) and, per
    push, whether its truth was on other timestamps."""
    with_truth = [k for k, p in enumerate(pushes) if p.truth is not None and len(p.truth) > 0]
    misaligned = [False] * len(pushes)
    if not with_truth:
        return None, misaligned
    truths = [pushes[k].truth for k in with_truth]
    t_len = np.array([len(t) for t in truths])
    t_dirs = directions[with_truth]
    fr = np.concatenate([np.asarray(t.friction_force_n, dtype=np.float64) for t in truths])
    raw = {"v_obj_mps": _project([t.linear_velocity_mps for t in truths], t_dirs, t_len),
           "a_obj_mps2": _project([t.com_acceleration_mps2 for t in truths], t_dirs, t_len),
           "f_push_n": _project([t.push_force_n for t in truths], t_dirs, t_len),
           "f_fric_n": np.sqrt((fr * fr).sum(axis=1)),
           "f_norm_n": np.concatenate([np.asarray(t.normal_force_n, dtype=np.float64) for t in truths]),
           "f_net_n": _project([t.net_force_n for t in truths], t_dirs, t_len)}
    n = int(lengths.sum())
    gidx = np.zeros(n, dtype=np.int64)
    ok = np.zeros(n, dtype=bool)
    offsets = np.concatenate([[0], np.cumsum(lengths)])
    t_off = np.concatenate([[0], np.cumsum(t_len)])
    for j, k in enumerate(with_truth):
        idx, good = _truth_index(pushes[k])
        gidx[offsets[k]:offsets[k + 1]] = idx + t_off[j]
        ok[offsets[k]:offsets[k + 1]] = good
        misaligned[k] = not bool(good.all())
    return {name: np.where(ok, v[gidx], np.nan) for name, v in raw.items()}, misaligned


def _quality_flags(push: PushRecord, v: np.ndarray, dt_s: float, misaligned: bool) -> list[str]:
    flags = list(push.quality_flags)
    t = np.asarray(push.ee.t_ns, dtype=np.int64)
    if len(t) > 1:
        step = np.diff(t)
        if (step <= 0).any():
            flags.append("non_monotonic_time")
        elif (np.abs(step * 1e-9 - dt_s) > 0.5 * dt_s).any():
            flags.append("timestamp_jitter")
        if np.mean(v[1:] == v[:-1]) > REPEAT_FRACTION_FLAG:
            flags.append("repeated_samples")
    if not np.isfinite(v).all():
        flags.append("non_finite_velocity")
    if misaligned:
        flags.append("truth_misaligned")
    return list(dict.fromkeys(flags))


def _mu_check_flag(push: PushRecord) -> str | None:
    labels = push.header.labels
    if labels.incline is None or labels.mu is None:
        return None
    from phypush_data.real.incline import mu_from_incline
    try:
        measured = mu_from_incline(labels.incline).mu_mean
    except Exception:  # a bad stored measurement is a flag here, not a crash
        return "mu_incline_invalid"
    return None if abs(measured - labels.mu) <= 1e-6 + 1e-3 * abs(measured) else "mu_incline_mismatch"


def _arrow(values: np.ndarray, dtype: pa.DataType) -> pa.Array:
    mask = ~np.isfinite(values) if values.dtype.kind == "f" else None
    if mask is not None and not mask.any():
        mask = None
    return pa.array(values, type=dtype, mask=mask)


def _episode_ids(ids: list[str], lengths: np.ndarray) -> pa.Array:
    codes = pa.array(np.repeat(np.arange(len(ids), dtype=np.int32), lengths))
    return pa.DictionaryArray.from_arrays(codes, pa.array(ids, type=pa.string())).cast(pa.string())


def batch_tables(pushes: Sequence[PushRecord], session: SessionInfo, *, recording: str, recording_sha256: str,
                 config: ConvertConfig) -> BatchTables:
    """Everything the dataset keeps about several pushes of one recording. Per-sample work is
    vectorised over the concatenated samples; the per-push loop only locates windows and builds rows."""
    pushes = [p for p in pushes if len(p.ee) > 0]
    dt_s = 1.0 / session.sample_rate_hz if session.sample_rate_hz and session.sample_rate_hz > 0 else 0.01
    lengths = np.array([len(p.ee) for p in pushes], dtype=np.int64)
    offsets = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
    starts = offsets[:-1]
    units = [_unit(p.header.direction) for p in pushes]
    directions = np.array([u if u is not None else (0.0, 1.0, 0.0) for u in units], dtype=np.float64).reshape(-1, 3)
    robot = session_robot(session.settings)  # the simulated robot profile, read once per recording
    if config.id_rule == ID_RULE_LEGACY:  # an older dataset being appended to keeps its ids' rule
        ids = [episode_id(recording_sha256, p.header.push_id) for p in pushes]
    else:
        ids = stable_episode_ids(session, robot, pushes)
    n = int(lengths.sum())
    t_ns = np.concatenate([np.asarray(p.ee.t_ns, dtype=np.int64) for p in pushes]) if pushes else np.empty(0, np.int64)
    v = _project([p.ee.linear_velocity_mps for p in pushes], directions, lengths)
    v_cmd = _project([p.ee.cmd_linear_velocity_mps for p in pushes], directions, lengths)
    x = _project([p.ee.position_m for p in pushes], directions, lengths)
    x = x - np.repeat(x[starts], lengths)
    a = np.zeros(n)
    if n > 1:
        a[1:] = np.diff(v) / dt_s
    a[starts] = 0.0
    truth, misaligned = _truth_signals(pushes, directions, lengths)
    cols: dict[str, pa.Array] = {
        "episode_id": _episode_ids(ids, lengths),
        "sample_index": pa.array((np.arange(n) - np.repeat(starts, lengths)).astype(np.int32)),
        "t_s": pa.array((t_ns - np.repeat(t_ns[starts], lengths)) * 1e-9), "t_ns": pa.array(t_ns),
        "x_ee_m": pa.array(x), "v_ee_mps": pa.array(v), "v_ee_cmd_mps": pa.array(v_cmd), "a_ee_mps2": pa.array(a)}
    for name in TRUTH_SIGNALS:
        cols[name] = _arrow(truth[name], pa.float64()) if truth else pa.nulls(n, pa.float64())
    with np.errstate(invalid="ignore"):
        newton = np.abs(truth["a_obj_mps2"]) > config.masks.newton_a_obj_mps2 if truth else np.zeros(n, bool)
        coulomb = np.abs(v) > config.masks.coulomb_v_mps
    cols["mask_newton"] = (pa.array(newton, mask=~np.isfinite(truth["a_obj_mps2"])) if truth
                           else pa.nulls(n, pa.bool_()))
    cols["mask_coulomb"] = pa.array(coulomb)
    samples = pa.Table.from_arrays([cols[f.name] for f in SAMPLES_SCHEMA], schema=SAMPLES_SCHEMA)
    windows, episodes = [], []
    for k, push in enumerate(pushes):
        lo, hi = int(offsets[k]), int(offsets[k + 1])
        has_truth = truth is not None and push.truth is not None and len(push.truth) > 0
        part = {name: arr[lo:hi] for name, arr in truth.items()} if has_truth else None
        window, episode = _push_rows(push, session, ids[k], recording, recording_sha256, config, dt_s, v[lo:hi],
                                     a[lo:hi], coulomb[lo:hi], part, newton[lo:hi], units[k] is None, misaligned[k])
        episode["direction"] = [float(c) for c in directions[k]]
        episode.update(_robot_columns(robot, push))
        if window is not None:
            windows.append(window)
        episodes.append(episode)
    return BatchTables(samples=samples, lengths=[int(m) for m in lengths], windows=windows, episodes=episodes)


def _robot_columns(robot: SessionRobot | None, push: PushRecord) -> dict[str, Any]:
    """The profile columns of an episode: the session's profile, and the push's drawn values
    (null for a push at the profile, a real push, or an older recording)."""
    drawn = [{"name": v.name, "value": float(v.value), "unit": v.unit} for v in push.header.randomized]
    return {"robot_profile": robot.profile_name if robot else None,
            "robot_profile_id": robot.profile_id if robot else None,
            "randomized": drawn or None}


def _push_rows(push: PushRecord, session: SessionInfo, eid: str, recording: str, recording_sha256: str,
               config: ConvertConfig, dt_s: float, v: np.ndarray, a: np.ndarray, coulomb: np.ndarray,
               truth: dict[str, np.ndarray] | None, newton: np.ndarray, bad_direction: bool,
               misaligned: bool) -> tuple[dict[str, Any] | None, dict[str, Any]]:
    """The window row (or None) and the episode row of one push."""
    header = push.header
    source = session.source.value
    contact_event = push.event(EventKind.CONTACT)
    hint = contact_event.sample_index if contact_event is not None and contact_event.sample_index >= 0 else None
    flags = _quality_flags(push, v, dt_s, misaligned)
    if (mu_flag := _mu_check_flag(push)) is not None:
        flags.append(mu_flag)
    reason: str | None = "bad_direction" if bad_direction else None
    location = None
    if reason is None and push.status is PushStatus.FAILED:
        reason = f"push_failed: {push.failure_reason or 'no reason recorded'}"
    elif reason is None and not push.complete:
        reason = "push_incomplete"
    if reason is None:
        try:
            location = locate_window(v, a, hint_index=hint, dt_s=dt_s, pre_contact=config.pre_contact,
                                     length=config.window_length, rule=config.contact)
        except WindowError as exc:
            reason = f"{exc.reason}: {exc}"
    reference = push.event(EventKind.REFERENCE_WINDOW)  # e.g. the published pipeline's window (imported logs)
    if location is not None and reference is not None and reference.sample_index >= 0 \
            and reference.sample_index != location.start:
        flags.append("window_differs_from_reference")
    window = None
    if location is not None:
        s, e = location.start, location.stop
        k = config.smoothing.samples_for(source)
        window = {"episode_id": eid, "window_start": s, "a_ee_mps2": a[s:e], "mask_coulomb": coulomb[s:e],
                  "velocity_mps": smoothed_window(v, location, k),
                  "mask_newton": None if truth is None else newton[s:e]}
        for name in TRUTH_SIGNALS:
            window[name] = None if truth is None else truth[name][s:e]
        if truth is not None and not all(np.isfinite(truth[nm][s:e]).all() for nm in TRUTH_SIGNALS):
            flags.append("truth_gap_in_window")
    labels = header.labels
    inc = labels.incline
    episode = {
        "episode_id": eid, "recording": recording, "recording_sha256": recording_sha256,
        "push_id": int(header.push_id), "origin_dataset_id": None, "lab": session.lab, "source": source,
        "robot": session.robot_model, "controller": session.controller, "object": header.object_id,
        "object_shape": header.geometry.shape, "object_size_m": [float(x) for x in header.geometry.size_m],
        "surface": header.surface_id, "mass_kg": labels.mass_kg, "mass_source": labels.mass_source.value,
        "mu": labels.mu, "mu_source": labels.mu_source.value,
        "mu_incline_theta_deg": inc.theta_deg if inc else None,
        "mu_incline_distance_m": inc.distance_m if inc else None,
        "mu_incline_times_s": [float(t) for t in inc.times_s] if inc else None,
        "commanded_speed_mps": float(header.commanded_speed_mps), "seed": header.seed,
        "sample_rate_hz": float(1.0 / dt_s), "n_samples": len(v),
        "status": push.status.value if push.status else "incomplete", "failure_reason": push.failure_reason,
        "quality_flags": flags, "contact_event_index": hint,
        "contact_index": location.contact_index if location else None,
        "window_start": location.start if location else None, "window_length": config.window_length,
        "smoothing": config.smoothing.label_for(source), "valid": location is not None,
        "invalid_reason": reason}
    return window, episode


def push_tables(push: PushRecord, session: SessionInfo, *, recording: str, recording_sha256: str,
                config: ConvertConfig) -> PushTables:
    """Everything the dataset keeps about one push."""
    b = batch_tables([push], session, recording=recording, recording_sha256=recording_sha256, config=config)
    return PushTables(samples=b.samples, window=b.windows[0] if b.windows else None, episode=b.episodes[0])


def windows_table(rows: list[dict[str, Any]], length: int) -> pa.Table:
    """Stack window rows into fixed-size-list columns (one numpy stack per column)."""
    schema = windows_schema(length)
    n = len(rows)
    arrays = [pa.array([r["episode_id"] for r in rows], type=pa.string()),
              pa.array(np.array([r["window_start"] for r in rows], dtype=np.int32))]
    for name, dtype, *_ in WINDOW_SIGNALS:
        np_dtype = np.bool_ if pa.types.is_boolean(dtype) else np.float32
        present = np.array([r[name] is not None for r in rows], dtype=bool)
        block = np.zeros((n, length), dtype=np_dtype)
        if present.any():
            block[present] = np.stack([r[name] for r in rows if r[name] is not None]).astype(np_dtype)
        values = pa.array(block.ravel(), type=dtype)
        arr = pa.FixedSizeListArray.from_arrays(values, length, mask=pa.array(~present))
        arrays.append(arr)
    return pa.Table.from_arrays(arrays, schema=schema)


def episodes_table(rows: list[dict[str, Any]], extra: dict[str, list] | None = None) -> pa.Table:
    """Episode rows (+ placement columns in ``extra``) as a table with the episodes schema."""
    data = {f.name: [r.get(f.name) for r in rows] for f in EPISODES_SCHEMA}
    for name, values in (extra or {}).items():
        data[name] = values
    for name in ("domain", "split", "data_file"):
        data[name] = [v if v is not None else "" for v in data[name]]
    data["data_row_group"] = [v if v is not None else -1 for v in data["data_row_group"]]
    return pa.Table.from_pydict(data, schema=EPISODES_SCHEMA)
