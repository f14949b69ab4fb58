"""Checkpoints and run-folder files: atomic writes, weights with their config, loading.

A weights file (``best.pt``, ``final.pt``) is a dict::

    {"format": "phypush-model/1", "model_config": {...}, "run_config": {...},
     "state_dict": {...}, "epoch": int, "val": {...}}

so a model can be rebuilt from the file alone. ``last.pt`` (resume state) adds the optimiser,
scheduler, RNG states and the metrics history. Every write goes to a temporary file in the
same folder and is moved into place with ``os.replace``: a run killed mid-write keeps the
previous complete file.
"""
from __future__ import annotations

import json
import os
import pickle
import tempfile
from pathlib import Path
from typing import Any

import torch

from phypush_data.errors import InputError
from phypush_model.config import ModelConfig, RunConfig
from phypush_model.model import PhyPushEstimator

FORMAT = "phypush-model/1"
WEIGHT_FILES = ("best.pt", "final.pt")


def temp_path(folder: Path, suffix: str) -> Path:
    fd, name = tempfile.mkstemp(dir=folder, prefix=".tmp-", suffix=suffix)
    os.close(fd)
    return Path(name)


def atomic_torch_save(obj: Any, path: Path) -> None:
    path = Path(path)
    tmp = temp_path(path.parent, ".pt")
    try:
        torch.save(obj, tmp)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def atomic_write_text(path: Path, text: str) -> None:
    path = Path(path)
    tmp = temp_path(path.parent, path.suffix or ".txt")
    try:
        tmp.write_text(text)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_json(path: Path, obj: Any) -> None:
    atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=False, default=str) + "\n")


def weights_payload(model: PhyPushEstimator, run: RunConfig, *, epoch: int,
                    val: dict[str, Any] | None = None) -> dict[str, Any]:
    state = {k: v.detach().cpu() for k, v in model.state_dict().items()}
    return {"format": FORMAT, "model_config": model.cfg.to_dict(), "run_config": run.to_dict(),
            "state_dict": state, "epoch": int(epoch), "val": dict(val or {})}


def resolve_weights(run_or_file: str | Path, which: str = "best") -> Path:
    """The weights file of a run folder (``best`` or ``final``), or the file itself."""
    path = Path(run_or_file)
    if path.is_file():
        return path
    if not path.is_dir():
        raise InputError("no such run folder or checkpoint", path=path)
    for name in (f"{which}.pt", *WEIGHT_FILES):
        if (path / name).is_file():
            return path / name
    raise InputError("run folder holds no best.pt or final.pt", path=path,
                     hint="train it first (phypush-model train), or wait until it finishes")


def load_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> dict[str, Any]:
    """The checkpoint dict of ``path``, read with torch's restricted unpickler.

    ``weights_only=True`` admits tensors, containers and plain values only, so a shared run cannot
    execute code while it loads; a file that needs anything else is refused in one line.
    """
    path = Path(path)
    try:
        ckpt = torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise InputError(f"refused: checkpoint holds objects other than tensors and plain values ({first})",
                         path=path, hint="only load runs from sources you trust; PhyPush runs never need this"
                         ) from exc
    except Exception as exc:  # noqa: BLE001 - any unreadable file is the user's input problem
        raise InputError(f"cannot read checkpoint: {_one_line(exc)}", path=path) from exc
    if not isinstance(ckpt, dict) or ckpt.get("format") != FORMAT:
        raise InputError(f"not a PhyPush model checkpoint (expected format {FORMAT})", path=path)
    return ckpt


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return (text[:200] + "...") if len(text) > 200 else (text or type(exc).__name__)


def load_model(run_or_file: str | Path, *, which: str = "best",
               device: str | torch.device = "cpu") -> tuple[PhyPushEstimator, dict[str, Any]]:
    """(model in eval mode, checkpoint dict without the state) from a run folder or file."""
    path = resolve_weights(run_or_file, which)
    ckpt = load_checkpoint(path, map_location=device)
    try:
        model = PhyPushEstimator(ModelConfig.from_dict(ckpt["model_config"]))
        model.load_state_dict(ckpt["state_dict"])
    except (KeyError, TypeError, ValueError, RuntimeError) as exc:
        raise InputError(f"checkpoint does not match its model config: {_one_line(exc)}", path=path) from exc
    model.to(device).eval()
    meta = {k: v for k, v in ckpt.items() if k not in ("state_dict",)}
    meta["path"] = str(path)
    return model, meta
