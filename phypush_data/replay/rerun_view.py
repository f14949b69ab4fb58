"""Write pushes to a Rerun recording (.rrd): 3-D scene, time series, labels, model attention.

Rerun is an optional extra (``pip install 'phypush[replay]'``) and is imported only here, inside
the functions, so ``import phypush_data.replay`` works without it. Pushes stream in one at a time
and go out with ``send_columns`` (one call per signal per ~20,000 samples, never one per sample), so a
1,000-push replay keeps one push in memory. The file is written under a temporary name and moved
into place after the stream is closed (that writes the RRD footer), so an interrupted replay never
leaves a half-written .rrd under the requested name. ``.rrd`` files are views, rebuilt from the
recordings: a Rerun release reads only the previous release's files.
"""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable

import numpy as np

from phypush_data.errors import InputError, PhyPushError
from phypush_data.replay import blueprint as bp
from phypush_data.replay import scene
from phypush_data.replay.pushes import PushEstimate, ReplayPush

INSTALL_HINT = "pip install 'phypush[replay]'"
APPLICATION_ID = "phypush_replay"
TABLE_RGB = (170, 140, 110)
OBJECT_RGB = (51, 128, 230)
PAD_RGB = (230, 102, 26)
FORCE_SERIES = (("push", "f_push_n"), ("friction", "f_fric_n"), ("normal", "f_norm_n"), ("net", "f_net_n"))

EstimateFn = Callable[[ReplayPush], "PushEstimate | None"]  # a model run, adapted by the CLI


class ReplayDependencyError(PhyPushError):
    """An optional dependency of the replay (rerun-sdk) is not installed."""


@dataclass(frozen=True)
class ReplayStats:
    path: Path
    pushes: int
    samples: int  # EE velocity samples written (= samples recorded, summed over pushes)
    bytes: int
    with_robot: int  # pushes drawn with the Panda's links
    with_model: int  # pushes with a model estimate


def load_rerun():
    """``(rerun, rerun.blueprint)``, or a one-line error saying how to install them."""
    try:
        import rerun as rr
        import rerun.blueprint as rrb
    except ImportError:
        raise ReplayDependencyError("rerun-sdk is not installed", hint=f"install it with: {INSTALL_HINT}") from None
    return rr, rrb


def write_rrd(pushes: Iterable[ReplayPush], out: str | Path, *, estimate: EstimateFn | None = None,
              recording_name: str = "") -> ReplayStats:
    """Replay ``pushes`` (any iterable; consumed once, lazily) into ``out``."""
    rr, rrb = load_rerun()
    out = Path(out)
    it = iter(pushes)
    first = next(it, None)  # a selection error surfaces here, before any file exists
    if first is None:
        raise InputError("nothing to replay: the selection holds no push")
    second = next(it, None)
    layout = bp.build(rrb, has_forces=first.signals.truth is not None, has_model=estimate is not None,
                      push_span_s=_duration_s(first), many=second is not None)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.tmp-{os.getpid()}")
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=uuid.uuid4())
    rec.save(tmp, default_blueprint=layout)
    writer = _Writer(rr, rec, estimate)
    ok = False
    try:
        with rec:  # leaving the block flushes and finalises the file sink: the RRD footer is written
            if recording_name:
                rec.send_recording_name(recording_name)
            writer.statics()
            writer.push(first)
            for push in ([second] if second is not None else []):
                writer.push(push)
            for push in it:
                writer.push(push)
            writer.columns.flush()
        rec.disconnect()
        ok = True
    finally:
        if not ok:
            tmp.unlink(missing_ok=True)
    os.replace(tmp, out)
    return ReplayStats(out, writer.n_pushes, writer.n_samples, out.stat().st_size, writer.n_robot, writer.n_model)


def _duration_s(push: ReplayPush) -> float:
    t = push.signals.t_s
    return float(t[-1] - t[0]) if len(t) else 0.0


def has_display() -> bool:
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def open_viewer(path: str | Path) -> bool:
    """Open ``path`` in the Rerun viewer (detached) when a display exists; False when none does."""
    load_rerun()
    if not has_display():
        return False
    exe = shutil.which("rerun")
    cmd = [exe, str(path)] if exe else [sys.executable, "-m", "rerun", str(path)]
    subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                     start_new_session=True)
    return True


def _rgb(rgb) -> list[int]:
    return [int(c) for c in rgb]


class _Columns:
    """Time series and transforms of several pushes, sent as one chunk per entity.

    Every ``send_columns`` call becomes its own chunk with ~2-3 KiB of Arrow metadata, and the
    file footer keeps one manifest entry per chunk in memory; ~25 entities per push would make a
    1,000-push replay 25,000 chunks. Buffering ``FLUSH_ROWS`` rows first cuts that ~100x while
    memory stays bounded (Clears and one-off shapes go through Rerun's own batcher instead)."""

    FLUSH_ROWS = 20_000  # EE samples buffered before a flush

    def __init__(self, rr, rec):
        self.rr, self.rec = rr, rec
        self.parts: dict[str, tuple[str, list]] = {}
        self.rows = 0

    def add(self, entity: str, kind: str, t_s: np.ndarray, *arrays: np.ndarray) -> None:
        self.parts.setdefault(entity, (kind, []))[1].append((t_s, arrays))

    def flush(self) -> None:
        rr = self.rr
        for entity, (kind, parts) in self.parts.items():
            t = np.concatenate([p[0] for p in parts])
            cols = [np.concatenate([p[1][i] for p in parts]) for i in range(len(parts[0][1]))]
            if kind == "scalars":
                columns = rr.Scalars.columns(scalars=cols[0])
            else:
                columns = rr.Transform3D.columns(translation=cols[0], quaternion=cols[1])
            self.rec.send_columns(entity, indexes=[rr.TimeColumn(bp.TIMELINE, duration=t)], columns=columns)
        self.parts.clear()
        self.rows = 0


class _Writer:
    """Logs pushes one after another on the ``time`` timeline."""

    def __init__(self, rr, rec, estimate: EstimateFn | None):
        self.rr, self.rec, self.estimate = rr, rec, estimate
        self.offset_s = 0.0
        self.n_pushes = self.n_samples = self.n_robot = self.n_model = 0
        self._styled: set[str] = set()
        self.columns = _Columns(rr, rec)
        self._link_shapes: list | None = None
        self._arm_shown = False
        self._object_shape: tuple | None = None

    # -- things that never change -------------------------------------------------------------
    def statics(self) -> None:
        rr, rec = self.rr, self.rec
        rec.log(bp.WORLD, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        rec.log(bp.TABLE, rr.Boxes3D(centers=[scene.TABLE_CENTER_M], half_sizes=[scene.TABLE_HALF_SIZE_M],
                                     colors=[_rgb(TABLE_RGB)], fill_mode="solid"), static=True)

    def _style(self, entity: str) -> None:
        """Series names and colours, logged statically the first time an entity gets data."""
        if entity in self._styled:
            return
        self._styled.add(entity)
        if entity in bp.SERIES:
            name, rgb, width = bp.SERIES[entity]
            self.rec.log(entity, self.rr.SeriesLines(names=name, colors=_rgb(rgb), widths=width), static=True)
        elif entity in bp.MARKERS:
            name, rgb, size = bp.MARKERS[entity]
            self.rec.log(entity, self.rr.SeriesPoints(names=name, colors=_rgb(rgb), marker_sizes=size,
                                                      markers="diamond"), static=True)

    def _series(self, entity: str, t_s: np.ndarray, values: np.ndarray | None) -> int:
        if values is None:
            return 0
        v = np.asarray(values, dtype=np.float64)
        keep = np.isfinite(v)  # a NaN would draw nothing but still cost a row
        if not keep.any():
            return 0
        self._style(entity)
        self.columns.add(entity, "scalars", t_s[keep], v[keep])
        return int(keep.sum())

    def _at(self, t_s: float) -> None:
        self.rec.set_time(bp.TIMELINE, duration=float(t_s))

    # -- one push --------------------------------------------------------------------------------
    def push(self, push: ReplayPush) -> None:
        rr, rec = self.rr, self.rec
        sig = push.signals
        if len(sig) == 0:
            return
        t0 = self.offset_s
        t = t0 + (sig.t_s - sig.t_s[0])
        if self.n_pushes:  # holes in the plots between pushes
            self._at(t0 - 0.5 * bp.PUSH_GAP_S)
            for entity in bp.CLEARED_BETWEEN_PUSHES:
                rec.log(entity, rr.Clear(recursive=True))
        est = self.estimate(push) if self.estimate is not None and push.window is not None else None
        self._at(t[0])
        rec.log(bp.LABELS, rr.TextDocument(labels_markdown(push, est), media_type=rr.MediaType.MARKDOWN))
        self.n_samples += self._series(f"{bp.VELOCITY}/ee_measured", t, sig.v_ee_mps)
        self._series(f"{bp.VELOCITY}/ee_commanded", t, sig.v_ee_cmd_mps)
        self._series(f"{bp.ACCELERATION}/ee", t, sig.a_ee_mps2)
        if sig.truth is not None:
            tr = sig.truth
            self._series(f"{bp.VELOCITY}/object", t, tr["v_obj_mps"])
            self._series(f"{bp.ACCELERATION}/object", t, tr["a_obj_mps2"])
            for name, col in FORCE_SERIES:
                self._series(f"{bp.FORCE}/{name}", t, tr[col])
        self._window(push, t, est)
        self._scene(push, t)
        self.n_pushes += 1
        self.offset_s = float(t[-1]) + bp.PUSH_GAP_S
        self.columns.rows += len(t)
        if self.columns.rows >= _Columns.FLUSH_ROWS:
            self.columns.flush()

    def _window(self, push: ReplayPush, t: np.ndarray, est: PushEstimate | None) -> None:
        w, sig = push.window, push.signals
        if w is None:
            self._at(t[0])
            self.rec.log(bp.EVENTS, self.rr.TextLog(f"{push.key}: no model window ({push.invalid_reason})",
                                                    level="WARN"))
            return
        tw = t[w.start:w.stop]
        self._series(f"{bp.VELOCITY}/model_window", tw, w.velocity_mps)
        k = w.contact_index
        self._series(f"{bp.VELOCITY}/contact", t[k:k + 1], sig.v_ee_mps[k:k + 1])
        self._series(f"{bp.ACCELERATION}/contact", t[k:k + 1], sig.a_ee_mps2[k:k + 1])
        if sig.truth is not None:
            self._series(f"{bp.FORCE}/contact", t[k:k + 1], sig.truth["f_push_n"][k:k + 1])
        self._at(t[k])
        self.rec.log(bp.EVENTS, self.rr.TextLog(
            f"{push.key}: contact T_min at sample {k}; model window samples [{w.start}, {w.stop})"))
        if est is None:
            return
        n = min(len(tw), len(est.attn_mass), len(est.attn_mu))
        self._series(f"{bp.ATTENTION}/mass", tw[:n], est.attn_mass[:n])
        self._series(f"{bp.ATTENTION}/friction", tw[:n], est.attn_mu[:n])
        half = n // 2  # the losses' split: first half transient (Newton), second half steady (Coulomb)
        self._series(f"{bp.ATTENTION}/phase_boundary", tw[half:half + 1], np.zeros(1))
        self.n_model += 1

    def _scene(self, push: ReplayPush, t: np.ndarray) -> None:
        """Poses every sample; shapes only when they change (a ``log`` call costs ~0.2 ms, and
        between pushes the scene simply holds the last pose)."""
        rr, rec, track = self.rr, self.rec, push.scene
        self._at(t[0])
        g = push.geometry
        if (g, push.object_id) != self._object_shape:
            self._object_shape = (g, push.object_id)
            if g.shape == "cylinder" and len(g.size_m) >= 2:
                shape = rr.Cylinders3D(radii=[g.size_m[0]], lengths=[g.size_m[1]], colors=[_rgb(OBJECT_RGB)],
                                       labels=[push.object_id], fill_mode="solid")
            else:
                half = [0.5 * float(x) for x in (g.size_m if len(g.size_m) == 3 else (0.15, 0.15, 0.15))]
                shape = rr.Boxes3D(half_sizes=[half], colors=[_rgb(OBJECT_RGB)], labels=[push.object_id],
                                   fill_mode="solid")
            rec.log(bp.OBJECT, shape)
        self.columns.add(bp.OBJECT, "transform", t, _finite(track.object_position_m),
                         _unit_quats(track.object_orientation_xyzw))
        model = scene.panda_model()
        if self.n_pushes == 0:
            rec.log(bp.EE, rr.Boxes3D(half_sizes=[model.pad_half_size_m], colors=[_rgb(PAD_RGB)], fill_mode="solid"))
        self.columns.add(bp.EE, "transform", t, _finite(track.ee_position_m), _unit_quats(track.ee_orientation_xyzw))
        rec.log(bp.EE_PATH, rr.LineStrips3D([_finite(track.ee_position_m)], radii=[0.002], colors=[_rgb(PAD_RGB)]))
        q = track.joint_position_rad
        if q is not None and model.joints_match(q[0], track.ee_position_m[0]):
            self._robot(model, q, t)
            self.n_robot += 1
        elif self._arm_shown:  # this push has no (matching) joints: no arm frozen at the last pose
            rec.log(bp.ROBOT, rr.Clear(recursive=True))
            self._arm_shown = False

    def _robot(self, model: scene.RobotModel, q: np.ndarray, t: np.ndarray) -> None:
        positions, quats = model.link_poses(np.nan_to_num(q))
        for name, pos, quat in zip(model.link_names, positions, quats):
            self.columns.add(f"{bp.ROBOT}/{name}", "transform", t, pos, quat)
        if not self._arm_shown:  # the same shapes every push: logged again only after a Clear
            self._link_shapes = self._link_shapes or list(_link_shapes(self.rr, model))
            for entity, shape in self._link_shapes:
                self.rec.log(entity, shape)
            self._arm_shown = True


def _link_shapes(rr, model: scene.RobotModel):
    """(entity, archetype) for every link's visual primitives, grouped by kind."""
    for name, shapes in zip(model.link_names, model.primitives):
        for kind, plural in (("capsule", "capsules"), ("cylinder", "cylinders"), ("box", "boxes")):
            part = [s for s in shapes if s.kind == kind]
            if not part:
                continue
            colors = [_rgb([255 * c for c in s.rgba[:3]]) for s in part]
            where = [s.translation_m for s in part]
            turns = [s.quat_xyzw for s in part]
            if kind == "capsule":
                shape = rr.Capsules3D(lengths=[s.length_m for s in part], radii=[s.radius_m for s in part],
                                      translations=where, quaternions=turns, colors=colors, fill_mode="solid")
            elif kind == "cylinder":
                shape = rr.Cylinders3D(lengths=[s.length_m for s in part], radii=[s.radius_m for s in part],
                                       centers=where, quaternions=turns, colors=colors, fill_mode="solid")
            else:
                shape = rr.Boxes3D(half_sizes=[s.half_size_m for s in part], centers=where, quaternions=turns,
                                   colors=colors, fill_mode="solid")
            yield f"{bp.ROBOT}/{name}/{plural}", shape


def _finite(a: np.ndarray) -> np.ndarray:
    """Carry the last finite row forward (a viewer cannot place a NaN pose)."""
    a = np.asarray(a, dtype=np.float64)
    bad = ~np.isfinite(a).all(axis=1)
    if not bad.any():
        return a
    idx = np.where(~bad, np.arange(len(a)), 0)
    np.maximum.accumulate(idx, out=idx)
    out = a[idx]
    out[~np.isfinite(out)] = 0.0
    return out


def _unit_quats(q: np.ndarray) -> np.ndarray:
    q = _finite(q)
    norm = np.linalg.norm(q, axis=1, keepdims=True)
    return np.where(norm > 1e-9, q / np.where(norm > 1e-9, norm, 1.0), scene.IDENTITY_XYZW)


def _fmt(x: float | None, unit: str = "", digits: int = 3) -> str:
    return "unknown" if x is None or not np.isfinite(x) else f"{x:.{digits}f}{unit}"


def labels_markdown(push: ReplayPush, est: PushEstimate | None = None) -> str:
    """Ground truth (with provenance), status and, with a model, the estimate and where it looked."""
    lab, w = push.labels, push.window
    lines = [f"### {push.key} ({push.source}, {push.robot_model or 'robot ?'})",
             f"- object **{push.object_id}** ({push.geometry.shape} "
             f"{' x '.join(f'{s:.3f}' for s in push.geometry.size_m)} m) on **{push.surface_id}**",
             f"- mass **{_fmt(lab.mass_kg, ' kg')}** ({lab.mass_source.value}), "
             f"μ **{_fmt(lab.mu)}** ({lab.mu_source.value})",
             f"- status {push.status}" + (f": {push.failure_reason}" if push.failure_reason else "")
             + (f"; flags {', '.join(push.quality_flags)}" if push.quality_flags else ""),
             f"- {push.n_samples} samples at {push.sample_rate_hz:g} Hz"]
    if push.split or push.domain:
        lines.append(f"- split {push.split}, domain {push.domain}")
    if w is not None:
        lines.append(f"- contact T_min at sample {w.contact_index}; model window [{w.start}, {w.stop})")
    else:
        lines.append(f"- no model window: {push.invalid_reason}")
    lines.append(f"- object pose: {push.scene.object_pose_source}")
    if est is not None:
        half = len(est.attn_mass) // 2
        mass_share, mu_share = est.transient_share(half)
        lines += ["", "**Model estimate**",
                  f"- mass {_fmt(est.mass_kg, ' kg')} (true {_fmt(lab.mass_kg, ' kg')}), "
                  f"μ {_fmt(est.mu)} (true {_fmt(lab.mu)})",
                  f"- mass attention on the transient (window samples 0–{half - 1}): {100 * mass_share:.0f} %",
                  f"- friction attention on the steady phase ({half}–{2 * half - 1}): {100 * mu_share:.0f} %"]
    return "\n".join(lines)
