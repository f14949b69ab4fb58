"""What a conversion does, as one frozen record that is stored in meta/info.json."""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

from phypush_data.window import DEFAULT_PRE_CONTACT, DEFAULT_WINDOW_LENGTH, SMOOTHING_SAMPLES, ContactRule
from phypush_data.dataset.format import DEFAULT_MAX_FILE_BYTES, ID_RULE_LEGACY, ID_RULE_STABLE
from phypush_data.dataset.splits import SplitRules
from phypush_data.errors import DatasetError, InputError


@dataclass(frozen=True)
class Smoothing:
    """Trailing moving average of the window velocity (1 = none); contact detection always uses the
    raw velocity.

    New datasets use one rule for every source (``window.SMOOTHING_SAMPLES``, 3). Datasets written
    before format 1.1 smoothed only real pushes (sim 1, real 3); reading their settings keeps that,
    so an append stays comparable with what is already there."""

    sim_samples: int = SMOOTHING_SAMPLES
    real_samples: int = SMOOTHING_SAMPLES

    def __post_init__(self) -> None:
        if self.sim_samples < 1 or self.real_samples < 1:
            raise InputError(f"smoothing windows must be ≥ 1 sample, got sim={self.sim_samples}, "
                             f"real={self.real_samples}")

    @classmethod
    def every_source(cls, samples: int) -> "Smoothing":
        return cls(samples, samples)

    def samples_for(self, source: str) -> int:
        return self.real_samples if source == "real" else self.sim_samples

    def label_for(self, source: str) -> str:
        k = self.samples_for(source)
        return "none" if k <= 1 else f"trailing_mean_{k}"

    def to_dict(self) -> dict[str, Any]:
        return {"kind": "trailing_mean", "applies_to": "windows.velocity_mps",
                "contact_detection": "raw velocity",
                "samples": {"sim": self.sim_samples, "real": self.real_samples}}


@dataclass(frozen=True)
class MaskThresholds:
    newton_a_obj_mps2: float = 0.3  # mask_newton = |a_obj| > this
    coulomb_v_mps: float = 0.01  # mask_coulomb = |v_ee| > this (EE velocity, as the published code)

    def to_dict(self) -> dict[str, Any]:
        return {"mask_newton": {"signal": "a_obj_mps2", "rule": "abs > threshold",
                                "threshold": self.newton_a_obj_mps2, "unit": "m/s^2"},
                "mask_coulomb": {"signal": "v_ee_mps", "rule": "abs > threshold",
                                 "threshold": self.coulomb_v_mps, "unit": "m/s"}}


@dataclass(frozen=True)
class ConvertConfig:
    window_length: int = DEFAULT_WINDOW_LENGTH
    pre_contact: int = DEFAULT_PRE_CONTACT
    smoothing: Smoothing = field(default_factory=Smoothing)
    masks: MaskThresholds = field(default_factory=MaskThresholds)
    contact: ContactRule = field(default_factory=ContactRule)
    splits: SplitRules = field(default_factory=SplitRules)
    max_file_bytes: int = DEFAULT_MAX_FILE_BYTES  # per-sample files are cut after this size
    task_bytes: int = 32 * 1024 * 1024  # recordings are packed into worker tasks of about this size
    # How episode ids are made (format.py history): new datasets use stable-1; an appended 1.0/1.1
    # dataset keeps recording-sha256, so the ids already in it and the new ones follow one rule.
    id_rule: str = ID_RULE_STABLE

    def __post_init__(self) -> None:
        if self.window_length < 2:
            raise InputError(f"--window must be ≥ 2 samples, got {self.window_length}")
        if self.pre_contact < 0 or self.pre_contact >= self.window_length:
            raise InputError(f"--pre-contact must be in [0, window), got {self.pre_contact}")
        if self.max_file_bytes <= 0 or self.task_bytes <= 0:
            raise InputError("file and task sizes must be positive")
        if self.id_rule not in (ID_RULE_STABLE, ID_RULE_LEGACY):
            raise InputError(f"episode id rule {self.id_rule!r} is not {ID_RULE_STABLE!r} or {ID_RULE_LEGACY!r}")

    def window_dict(self) -> dict[str, Any]:
        return {"length": self.window_length, "pre_contact": self.pre_contact,
                "definition": "[T_min - pre_contact, T_min - pre_contact + length)",
                "contact": {"signal": "a_ee_mps2 (backward difference of raw v_ee_mps)",
                            "rule": "argmin near CONTACT event, else robust velocity-minimum search",
                            **self.contact.to_dict()},
                "smoothing": self.smoothing.to_dict()}

    def layout_key(self) -> dict[str, Any]:
        """What must match for pushes to share one dataset (windows must stay comparable)."""
        return {"window": self.window_dict(), "masks": self.masks.to_dict()}

    @classmethod
    def from_info(cls, info: dict[str, Any], *, path=None) -> "ConvertConfig":
        """The settings an existing dataset was made with."""
        rule = info.get("episode_id_rule", ID_RULE_LEGACY)  # absent: a 1.0/1.1 dataset
        if rule not in (ID_RULE_STABLE, ID_RULE_LEGACY):
            raise DatasetError(f"meta/info.json episode_id_rule {rule!r} is not one this build writes "
                               f"({ID_RULE_STABLE}, {ID_RULE_LEGACY})", path=path,
                               hint="convert into a new --out folder, or use the phypush version that wrote it")
        try:
            w = info["window"]
            c, s = w["contact"], w["smoothing"]["samples"]
            m = info["masks"]
            return cls(window_length=int(w["length"]), pre_contact=int(w["pre_contact"]),
                       smoothing=Smoothing(int(s["sim"]), int(s["real"])),
                       masks=MaskThresholds(float(m["mask_newton"]["threshold"]),
                                            float(m["mask_coulomb"]["threshold"])),
                       contact=ContactRule(int(c["edge_samples"]), float(c["edge_fraction"]),
                                           int(c["velocity_radius"]), int(c["hint_radius"])),
                       splits=SplitRules.from_dict(info["splits"], stored=True),
                       id_rule=rule)
        except (KeyError, TypeError, ValueError) as exc:
            raise DatasetError(f"meta/info.json lacks conversion settings ({exc!r})", path=path) from None

    def with_overrides(self, **changes: Any) -> "ConvertConfig":
        return replace(self, **{k: v for k, v in changes.items() if v is not None})
