"""The model's one door to PhyPush data: dataset windows -> tensors, recordings -> windows.

This is the only module of ``phypush_model`` that imports ``phypush_data`` beyond its errors.
It reads ``Dataset.windows()`` (the public contract in docs/CONTRACTS.md) and turns the rows
into a ``WindowSet``: one ``WindowBatch`` of float32 tensors plus the per-row metadata
(episode id, domain, split, source) the evaluation groups by.

Anything with a ``windows(split=, domain=)`` method returning a polars LazyFrame of those
columns is accepted as a dataset, which is how the tests feed synthetic data.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import polars as pl
import torch

from phypush_data.engine.storage import exclusive_new_file  # noqa: F401  (checkpoint.py's temp files)
from phypush_data.errors import DatasetError, InputError
from phypush_data.window import SMOOTHING_SAMPLES, model_window
from phypush_model.batch import SIGNAL_COLUMNS, WindowBatch

DOMAINS: tuple[str, ...] = ("seen", "ood_m", "ood_mu", "ood_m_mu")
SAMPLE_PERIOD_S = 0.01
# Runs trained before dataset format 1.1 record no window rule: their data smoothed only real
# windows (3 samples). Newer runs carry the rule of their dataset (``training_smoothing``).
LEGACY_SMOOTHING_SAMPLES = {"sim": 1, "real": 3}


@dataclass(frozen=True)
class WindowSet:
    """N windows as tensors plus their metadata (numpy arrays of str, one per row)."""

    batch: WindowBatch
    episode_id: np.ndarray
    domain: np.ndarray
    split: np.ndarray
    source: np.ndarray

    @property
    def n(self) -> int:
        return self.batch.n

    def where(self, rows: np.ndarray) -> WindowSet:
        """The subset of rows selected by a boolean mask."""
        rows = np.asarray(rows, dtype=bool)
        index = torch.from_numpy(np.flatnonzero(rows))
        return WindowSet(self.batch.select(index), self.episode_id[rows], self.domain[rows],
                         self.split[rows], self.source[rows])

    def labels(self) -> tuple[np.ndarray, np.ndarray]:
        """(mass_kg, mu) as float64 numpy arrays (NaN where unknown)."""
        return (self.batch.mass_kg.double().numpy(), self.batch.mu.double().numpy())

    def signal(self, name: str) -> np.ndarray | None:
        t = getattr(self.batch, name)
        return None if t is None else t.double().numpy()


def open_any(dataset: Any) -> Any:
    """A dataset object from a path, or the object itself when it already has ``windows()``."""
    if hasattr(dataset, "windows"):
        return dataset
    path = Path(dataset)
    if not path.exists():
        raise DatasetError("no such dataset folder", path=path,
                           hint="build one with `phypush-data convert`")
    try:
        from phypush_data import open_dataset
    except ImportError:  # the package's public surface is not assembled yet
        from phypush_data.dataset import open_dataset
    return open_dataset(path)


def dataset_identity(dataset: Any) -> dict[str, Any]:
    """What a run records about the data it was trained on (path, content id, counts)."""
    out: dict[str, Any] = {}
    if getattr(dataset, "path", None) is not None:
        out["path"] = str(dataset.path)
    try:
        out["content_id"] = str(dataset.content_id)
    except Exception:  # stand-ins and partial datasets have none  # noqa: BLE001
        pass
    info = getattr(dataset, "info", None) or {}
    if isinstance(info, dict):
        for key in ("name", "format_version", "window"):  # window: the cut and smoothing rule trained on
            if key in info:
                out[key] = info[key]
        if "counts" in info and isinstance(info["counts"], dict):
            out["windows_by_split_domain"] = info["counts"].get("windows_by_split_domain")
    return out


def _matrix(df: pl.DataFrame, name: str, length: int) -> np.ndarray | None:
    """An (N, length) float32 matrix from a fixed-size list column; None when all null/absent."""
    if name not in df.columns:
        return None
    s = df[name]
    if s.null_count() == len(s):
        return None
    if isinstance(s.dtype, pl.List):
        try:
            s = s.list.to_array(length)
        except pl.exceptions.ComputeError as exc:
            raise DatasetError(f"window column {name} is not {length} samples long: {exc}") from None
    values = np.array(s.to_numpy(), dtype=np.float32)  # a writable copy
    if values.ndim != 2 or values.shape[1] != length:
        raise DatasetError(f"window column {name} has shape {values.shape}, expected (N, {length})")
    return np.ascontiguousarray(values)


def _strings(df: pl.DataFrame, name: str, default: str) -> np.ndarray:
    if name not in df.columns:
        return np.full(df.height, default, dtype=object)
    return np.asarray(df[name].fill_null(default).cast(pl.Utf8).to_list(), dtype=object)


def windows_to_set(df: pl.DataFrame, *, window_len: int = 60) -> WindowSet:
    """Collected ``Dataset.windows()`` rows -> WindowSet (no per-row Python loops)."""
    if "velocity_mps" not in df.columns:
        raise DatasetError("windows table has no velocity_mps column")
    velocity = _matrix(df, "velocity_mps", window_len)
    if velocity is None or np.isnan(velocity).any():
        raise DatasetError("velocity_mps windows contain nulls or NaN")
    signals = {}
    for name in SIGNAL_COLUMNS:
        m = _matrix(df, name, window_len)
        signals[name] = None if m is None else torch.from_numpy(m)
    scalars = [torch.from_numpy(np.array(df[c].cast(pl.Float64).fill_null(float("nan")).to_numpy(),
                                         dtype=np.float32)) for c in ("mass_kg", "mu")]
    batch = WindowBatch(torch.from_numpy(velocity), scalars[0], scalars[1], **signals)
    return WindowSet(batch, _strings(df, "episode_id", ""), _strings(df, "domain", "unknown"),
                     _strings(df, "split", "test"), _strings(df, "source", "sim"))


def load_windows(dataset: Any, *, split: str | list[str] | None = None,
                 domain: str | list[str] | None = None, window_len: int = 60) -> WindowSet:
    """Windows of a dataset (a path or an object with ``windows()``), optionally filtered."""
    ds = open_any(dataset)
    frame = ds.windows(split=split, domain=domain)
    df = ds.collect(frame) if hasattr(ds, "collect") else frame.collect()  # stand-ins: plain frames
    if df.height == 0:
        raise DatasetError(f"no windows for split={split!r} domain={domain!r}",
                           path=getattr(ds, "path", None))
    return windows_to_set(df, window_len=window_len)


def training_sets(dataset: Any, *, window_len: int = 60) -> tuple[WindowSet, WindowSet]:
    """(train, val): seen-domain simulated windows with labels of the train and val splits."""
    ws = load_windows(dataset, window_len=window_len)
    mass_kg, mu = ws.labels()
    usable = (ws.domain == "seen") & np.isfinite(mass_kg) & np.isfinite(mu) & (ws.source != "real")
    train = usable & (ws.split == "train")
    if not train.any():
        raise DatasetError("the dataset has no labelled seen-domain windows in split 'train'",
                           path=getattr(open_any(dataset), "path", None))
    val = usable & (ws.split == "val")
    if not val.any():  # tiny datasets: validate on the training rows rather than not at all
        val = train
    return ws.where(train), ws.where(val)


# ---------------------------------------------------------------- raw traces -> model windows

def training_smoothing(run_config: dict[str, Any], source: str) -> int:
    """The smoothing (trailing-mean samples) the run's training data applied to pushes of ``source``."""
    try:
        samples = run_config["dataset"]["window"]["smoothing"]["samples"]
        return int(samples.get(source, samples["sim"]))
    except (KeyError, TypeError, AttributeError, ValueError):
        return LEGACY_SMOOTHING_SAMPLES.get(source, 1)


def window_from_trace(velocity_mps: np.ndarray, *, smoothing_samples: int = SMOOTHING_SAMPLES,
                      contact_index: int | None = None, window_len: int = 60
                      ) -> tuple[np.ndarray, int]:
    """(window, start) of a full push velocity trace, with the converter's contact rule.

    Uses ``phypush_data.convert`` (contact at the most negative EE acceleration, window from 3
    samples before it) so that training and inference cut windows identically. Contact
    detection runs on the raw trace; the window is then taken from the trace smoothed with a
    trailing mean of ``smoothing_samples`` (3 for real robot logs).
    """
    v = np.asarray(velocity_mps, dtype=np.float64).ravel()
    if not np.isfinite(v).all():
        raise InputError("velocity trace contains NaN or infinite values")
    if v.size == window_len:  # already a model window
        return _smooth(v, smoothing_samples), 0
    if v.size < window_len:
        raise InputError(f"velocity trace has {v.size} samples; a model window needs {window_len}")
    window, loc = model_window(v, hint_index=contact_index, length=window_len, smoothing_samples=smoothing_samples)
    return window, int(loc.start)


def _smooth(v: np.ndarray, samples: int) -> np.ndarray:
    if samples <= 1:
        return v
    c = np.cumsum(np.concatenate([[0.0], v]))
    idx = np.arange(1, v.size + 1)
    lo = np.maximum(idx - samples, 0)
    return (c[idx] - c[lo]) / (idx - lo)


def recording_files(path: str | Path) -> list[Path]:
    """An ``.mcap`` file as given, or a folder's ``*.mcap`` files (recursively, sorted): the converter's rule."""
    from phypush_data.recording import find_recordings

    return find_recordings([path])


def is_dataset_folder(path: str | Path) -> bool:
    return (Path(path) / "meta" / "info.json").is_file()


def recording_traces(path: str | Path) -> list[dict[str, Any]]:
    """EE velocity traces along the push axis of every complete push of an MCAP recording.

    Each item: ``push_id``, ``velocity_mps`` (n,), ``source`` ("sim"/"real"), ``mass_kg``,
    ``mu`` (labels or None), ``contact_index`` (recorded CONTACT sample or None).
    """
    from phypush_data.recording import read_recording

    recording = read_recording(path)
    source = getattr(recording.session.source, "value", str(recording.session.source))
    out = [_trace_of(push, source) for push in recording.pushes if push.complete]
    if not out:
        raise InputError("recording holds no complete pushes", path=path)
    return out


def _trace_of(push: Any, source: str) -> dict[str, Any]:
    header = push.header
    direction = np.asarray(header.direction, dtype=np.float64)
    direction = direction / max(float(np.linalg.norm(direction)), 1e-12)
    v = np.asarray(push.ee.linear_velocity_mps, dtype=np.float64) @ direction
    contact = None
    for event in push.events:
        if getattr(event.kind, "value", event.kind) == "contact" and event.sample_index >= 0:
            contact = int(event.sample_index)
            break
    return {"push_id": int(header.push_id), "velocity_mps": v, "contact_index": contact,
            "source": source, "mass_kg": header.labels.mass_kg, "mu": header.labels.mu}
