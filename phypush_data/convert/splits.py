"""Split and conversion rules from a small config file (TOML or JSON).

The rules themselves (domains, grouped seeded splits) live in ``phypush_data.dataset.splits`` so
that ``merge`` can re-derive them without importing ``convert``. Example ``splits.toml``::

    [splits]
    seed = 42
    method = "hash"              # or "shuffle" (exact proportions)
    group_by = ["episode_id"]    # e.g. ["object", "mass_kg", "surface"] for real logs
    test_only_sources = ["real"]
    [splits.fractions]
    train = 0.72
    val = 0.08
    test = 0.20
    [splits.domains]
    mass_seen_kg = [0.2, 2.0]
    mu_seen = [0.15, 0.5]
    [window]
    length = 60
    pre_contact = 3
    [smoothing]
    samples = 3          # one rule for simulated and real pushes

A file holding only the ``[splits]`` keys at top level is accepted too.
"""
from __future__ import annotations

import json
import tomllib
from pathlib import Path
from typing import Any

from phypush_data.convert.config import ConvertConfig, MaskThresholds, Smoothing
from phypush_data.dataset.splits import DomainRanges, SplitRules, assign, domain_expr
from phypush_data.errors import InputError

__all__ = ["DomainRanges", "SplitRules", "assign", "domain_expr", "load_config_file", "apply_config"]

_SECTIONS = {"splits", "window", "smoothing", "masks"}


def load_config_file(path: str | Path) -> dict[str, Any]:
    """Parse a TOML (``.toml``) or JSON file into its sections."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise InputError("config file not found", path=path) from None
    try:
        data = tomllib.loads(raw.decode("utf-8")) if path.suffix.lower() == ".toml" else json.loads(raw)
    except (tomllib.TOMLDecodeError, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot parse config ({exc})", path=path) from None
    if not isinstance(data, dict):
        raise InputError("config must be a table/object at top level", path=path)
    if not set(data) & _SECTIONS:
        data = {"splits": data}
    unknown = set(data) - _SECTIONS
    if unknown:
        raise InputError(f"unknown config section(s) {sorted(unknown)}; known: {sorted(_SECTIONS)}", path=path)
    return data


def apply_config(base: ConvertConfig, sections: dict[str, Any], *, path: str | Path | None = None) -> ConvertConfig:
    """``base`` with the file's sections applied."""
    try:
        changes: dict[str, Any] = {}
        if "splits" in sections:
            changes["splits"] = SplitRules.from_dict(sections["splits"])
        if "window" in sections:
            w = sections["window"]
            _only(w, {"length", "pre_contact"}, "window")
            changes["window_length"] = int(w.get("length", base.window_length))
            changes["pre_contact"] = int(w.get("pre_contact", base.pre_contact))
        if "smoothing" in sections:
            s = sections["smoothing"]
            _only(s, {"samples"}, "smoothing")
            changes["smoothing"] = Smoothing.every_source(int(s.get("samples", base.smoothing.real_samples)))
        if "masks" in sections:
            m = sections["masks"]
            _only(m, {"newton_a_obj_mps2", "coulomb_v_mps"}, "masks")
            changes["masks"] = MaskThresholds(float(m.get("newton_a_obj_mps2", base.masks.newton_a_obj_mps2)),
                                              float(m.get("coulomb_v_mps", base.masks.coulomb_v_mps)))
        return base.with_overrides(**changes)
    except InputError as exc:
        if path is None:
            raise
        raise InputError(str(exc), path=path) from None
    except (TypeError, ValueError, AttributeError) as exc:
        raise InputError(f"bad config value ({exc})", path=path) from None


def _only(section: Any, keys: set[str], name: str) -> None:
    if not isinstance(section, dict):
        raise InputError(f"[{name}] must be a table")
    unknown = set(section) - keys
    if unknown:
        raise InputError(f"unknown key(s) {sorted(unknown)} in [{name}]; known: {sorted(keys)}")
