"""Checkpoints and run-folder files: atomic writes, weights with their config, loading.

A weights file (``best.pt``, ``final.pt``) is a dict::

    {"format": "phypush-model/1", "architecture": "transformer" | "physics", "model_config": {...},
     "run_config": {...}, "state_dict": {...}, "epoch": int, "val": {...}}

so a model can be rebuilt from the file alone (a file without ``architecture`` predates the
choice and is the Transformer). An exported model folder (``phypush_model.export``:
``model.json`` + ``model.safetensors`` + JSON config) loads the same way; ``load_model`` takes either. ``last.pt`` (resume state) adds the optimiser,
scheduler, RNG states and the metrics history. Every write goes to a temporary file in the
same folder and is moved into place with ``os.replace``: a run killed mid-write keeps the
previous complete file.
"""
from __future__ import annotations

import json
import os
import pickle
import secrets
from pathlib import Path
from typing import Any

import torch

from phypush_data.errors import InputError
from phypush_model import architectures
from phypush_model.config import RunConfig
from phypush_model.data import exclusive_new_file

FORMAT = "phypush-model/1"
WEIGHT_FILES = ("best.pt", "final.pt")
FOLDER_FORMAT = "phypush-model-folder/1"  # an exported, shareable model folder
MODEL_INDEX = "model.json"
WEIGHTS_FILE = "model.safetensors"


def temp_path(folder: Path, suffix: str) -> Path:
    """A new, empty, uniquely named file in ``folder`` ending in ``suffix`` (matplotlib reads the
    format from it), created as ``phypush_data``'s temp files are."""
    return exclusive_new_file(lambda: Path(folder) / f".tmp-{secrets.token_hex(6)}{suffix}")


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


def weights_payload(model: torch.nn.Module, run: RunConfig, *, epoch: int,
                    val: dict[str, Any] | None = None) -> dict[str, Any]:
    state = {k: v.detach().cpu() for k, v in model.state_dict().items()}
    return {"format": FORMAT, "architecture": architectures.name_of(model), "model_config": model.cfg.to_dict(),
            "run_config": run.to_dict(), "state_dict": state, "epoch": int(epoch), "val": dict(val or {})}


def checkpoint_architecture(ckpt: dict[str, Any]) -> str:
    """The architecture a checkpoint dict names (its own field, else its run config's, else the Transformer)."""
    name = ckpt.get("architecture") or (ckpt.get("run_config") or {}).get("architecture")
    return str(name or architectures.DEFAULT_ARCHITECTURE)


def resolve_weights(run_or_file: str | Path, which: str = "best") -> Path:
    """The weights file of a run folder (``best`` or ``final``), or the file itself."""
    path = Path(run_or_file)
    if path.is_file():
        return path
    if is_model_folder(path):
        return path / WEIGHTS_FILE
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
               device: str | torch.device = "cpu") -> tuple[torch.nn.Module, dict[str, Any]]:
    """(model in eval mode, checkpoint dict without the state) from a run folder or file."""
    if is_model_folder(Path(run_or_file)):
        return load_model_folder(run_or_file, device=device)
    path = resolve_weights(run_or_file, which)
    ckpt = load_checkpoint(path, map_location=device)
    try:
        model = architectures.build(checkpoint_architecture(ckpt), ckpt["model_config"])
        model.load_state_dict(ckpt["state_dict"])
    except (KeyError, TypeError, ValueError, RuntimeError) as exc:
        raise InputError(f"checkpoint does not match its model config: {_one_line(exc)}", path=path) from exc
    model.to(device).eval()
    meta = {k: v for k, v in ckpt.items() if k not in ("state_dict",)}
    meta["architecture"] = architectures.name_of(model)
    meta["path"] = str(path)
    return model, meta


# -- exported model folders ------------------------------------------------------------------------
def is_model_folder(path: str | Path) -> bool:
    return Path(path).is_dir() and (Path(path) / MODEL_INDEX).is_file()


def _folder_json(folder: Path, name: str) -> Any:
    path = folder / name
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise InputError(f"model folder lacks {name}", path=folder) from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"cannot read {name}: {_one_line(exc)}", path=folder) from None


def sha256_file(path: Path) -> str:
    """Hex sha256 of a file, read in 1 MiB blocks (model folders list one per file)."""
    import hashlib

    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(1 << 20):
            h.update(block)
    return h.hexdigest()


def load_model_folder(folder: str | Path, *, device: str | torch.device = "cpu"
                      ) -> tuple[torch.nn.Module, dict[str, Any]]:
    """(model in eval mode, meta) of an exported model folder.

    Only JSON and safetensors are read (a safetensors file is a JSON header plus raw tensor
    bytes), so nothing in the folder can run code; every file listed in model.json must match its
    sha256, and a file that is not what it claims is refused in one line."""
    from safetensors.torch import load_file

    folder = Path(folder)
    index = _folder_json(folder, MODEL_INDEX)
    if not isinstance(index, dict) or index.get("format") != FOLDER_FORMAT:
        raise InputError(f"not a PhyPush model folder ({MODEL_INDEX} format is not {FOLDER_FORMAT})", path=folder)
    sums = index.get("sha256") if isinstance(index.get("sha256"), dict) else {}
    for name in (WEIGHTS_FILE, "model_config.json"):
        if name not in sums:
            raise InputError(f"{MODEL_INDEX} lists no sha256 of {name}", path=folder)
    for name, digest in sums.items():
        if not isinstance(name, str) or "/" in name or name.startswith(".") or not (folder / name).is_file():
            raise InputError(f"{MODEL_INDEX} lists {name!r}, which is not a file of the folder", path=folder)
        if sha256_file(folder / name) != digest:
            raise InputError(f"{name} does not match its sha256 in {MODEL_INDEX} (changed or damaged)", path=folder)
    weights = folder / WEIGHTS_FILE
    try:
        state = load_file(str(weights), device="cpu")
    except Exception as exc:  # noqa: BLE001 - safetensors raises its own error type for any bad header
        raise InputError(f"cannot read weights (not a valid safetensors file: {_one_line(exc)})", path=weights) from exc
    model_config = _folder_json(folder, "model_config.json")
    try:
        model = architectures.build(str(index.get("architecture") or architectures.DEFAULT_ARCHITECTURE),
                                    model_config)
        model.load_state_dict(state)
    except (KeyError, TypeError, ValueError, RuntimeError, AttributeError) as exc:
        raise InputError(f"weights do not match model_config.json: {_one_line(exc)}", path=folder) from exc
    model.to(device).eval()
    run_config = _folder_json(folder, "run_config.json") if (folder / "run_config.json").is_file() else {}
    metrics = _folder_json(folder, "metrics.json") if (folder / "metrics.json").is_file() else {}
    meta = {"format": index.get("checkpoint_format", FORMAT), "architecture": architectures.name_of(model),
            "model_config": model_config, "run_config": run_config,
            "epoch": index.get("epoch"), "val": (metrics or {}).get("checkpoint_val", {}), "path": str(weights),
            "license": index.get("license"), "dataset": index.get("dataset", {})}
    return model, meta
