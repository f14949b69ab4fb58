"""Domains (seen / OOD by label ranges) and train/val/test splits grouped by push.

Lives in ``dataset`` (not ``convert``) because ``merge`` re-derives splits and ``dataset`` never
imports ``convert``. Rules are plain frozen dataclasses stored in meta/info.json.

- Domain: ``seen`` when mass and μ are both inside their seen ranges; ``ood_m`` / ``ood_mu`` /
  ``ood_m_mu`` when one or both are outside; ``unknown`` when a label is missing.
- Split: only seen-domain pushes from sources that are not test-only are split into
  train/val/test; everything else is ``test``. Splitting is by group (default: the push itself),
  so no sample of one push — or one group — is in two splits. ``hash`` (default) gives each group
  a split from a seeded hash of its key: stable when pushes are appended or datasets merged.
  ``shuffle`` gives exact proportions from a seeded permutation of the sorted group keys.
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import polars as pl

from phypush_data.errors import InputError

DOMAINS = ("seen", "ood_m", "ood_mu", "ood_m_mu", "unknown")
SPLITS = ("train", "val", "test")
SplitMethod = Literal["hash", "shuffle"]


@dataclass(frozen=True)
class DomainRanges:
    """Seen ranges (closed intervals); paper defaults m ∈ [0.2, 2.0] kg, μ ∈ [0.15, 0.5]."""

    mass_seen_kg: tuple[float, float] = (0.2, 2.0)
    mu_seen: tuple[float, float] = (0.15, 0.5)

    def __post_init__(self) -> None:
        for name in ("mass_seen_kg", "mu_seen"):
            lo, hi = getattr(self, name)
            if not lo <= hi:
                raise InputError(f"domain range {name} = [{lo}, {hi}] is empty")

    def to_dict(self) -> dict[str, Any]:
        return {"mass_seen_kg": list(self.mass_seen_kg), "mu_seen": list(self.mu_seen)}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "DomainRanges":
        if not isinstance(d, dict):
            raise InputError(f"domain ranges must be a table of [low, high] pairs, got {d!r}")
        try:
            return cls(mass_seen_kg=_pair(d.get("mass_seen_kg", cls.mass_seen_kg)),
                       mu_seen=_pair(d.get("mu_seen", cls.mu_seen)))
        except (TypeError, ValueError):
            raise InputError(f"domain ranges must be [low, high] pairs, got {d!r}") from None


def _pair(x) -> tuple[float, float]:
    lo, hi = x
    return float(lo), float(hi)


@dataclass(frozen=True)
class SplitRules:
    seed: int = 42
    train: float = 0.72
    val: float = 0.08
    test: float = 0.20
    group_by: tuple[str, ...] = ("episode_id",)
    method: SplitMethod = "hash"
    test_only_sources: tuple[str, ...] = ("real",)
    domains: DomainRanges = field(default_factory=DomainRanges)

    def __post_init__(self) -> None:
        fr = (self.train, self.val, self.test)
        if any(f < 0 for f in fr) or abs(sum(fr) - 1.0) > 1e-9:
            raise InputError(f"split fractions train/val/test = {fr} must be ≥ 0 and sum to 1")
        if self.method not in ("hash", "shuffle"):
            raise InputError(f"split method {self.method!r} is not 'hash' or 'shuffle'")
        if not self.group_by:
            raise InputError("split group_by needs at least one column (e.g. episode_id)")

    def to_dict(self) -> dict[str, Any]:
        return {"seed": self.seed, "fractions": {"train": self.train, "val": self.val, "test": self.test},
                "group_by": list(self.group_by), "method": self.method,
                "test_only_sources": list(self.test_only_sources), "domains": self.domains.to_dict()}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "SplitRules":
        """Build from the info.json / config-file form; unknown keys are an error (typos)."""
        if not isinstance(d, dict) or not isinstance(d.get("fractions", {}), dict):
            raise InputError(f"split rules must be a table with a 'fractions' table, got {d!r}"[:200])
        known = {"seed", "fractions", "group_by", "method", "test_only_sources", "domains"}
        unknown = set(d) - known
        if unknown:
            raise InputError(f"unknown split rule key(s) {sorted(unknown)}; known: {sorted(known)}")
        fr = d.get("fractions", {})
        if set(fr) - set(SPLITS):
            raise InputError(f"split fractions may only name {SPLITS}, got {sorted(fr)}")
        base = cls()
        try:
            return cls(seed=int(d.get("seed", base.seed)),
                       train=float(fr.get("train", base.train)), val=float(fr.get("val", base.val)),
                       test=float(fr.get("test", base.test)),
                       group_by=tuple(str(c) for c in d.get("group_by", base.group_by)),
                       method=d.get("method", base.method),
                       test_only_sources=tuple(str(s) for s in d.get("test_only_sources", base.test_only_sources)),
                       domains=DomainRanges.from_dict(d.get("domains", {})))
        except (TypeError, ValueError) as exc:
            raise InputError(f"bad split rules ({exc})") from None


def domain_expr(ranges: DomainRanges) -> pl.Expr:
    """Polars expression giving the domain from ``mass_kg`` and ``mu``."""
    m, mu = pl.col("mass_kg"), pl.col("mu")
    m_in = m.is_between(*ranges.mass_seen_kg, closed="both")
    mu_in = mu.is_between(*ranges.mu_seen, closed="both")
    return (pl.when(m.is_null() | mu.is_null()).then(pl.lit("unknown"))
            .when(m_in & mu_in).then(pl.lit("seen"))
            .when(~m_in & mu_in).then(pl.lit("ood_m"))
            .when(m_in & ~mu_in).then(pl.lit("ood_mu"))
            .otherwise(pl.lit("ood_m_mu")))


def _group_keys(df: pl.DataFrame, group_by: tuple[str, ...]) -> pl.Series:
    missing = [c for c in group_by if c not in df.columns]
    if missing:
        raise InputError(f"split group_by column(s) {missing} are not episode columns")
    parts = [pl.col(c).cast(pl.String).fill_null("<null>") for c in group_by]
    return df.select(pl.concat_str(parts, separator="\x1f").alias("key"))["key"]


def _hash_unit(seed: int, keys: list[str]) -> np.ndarray:
    out = np.empty(len(keys))
    for i, key in enumerate(keys):
        digest = hashlib.blake2b(f"{seed}\x1e{key}".encode(), digest_size=8).digest()
        out[i] = int.from_bytes(digest, "big") / 2.0**64
    return out


def assign(episodes: pl.DataFrame, rules: SplitRules) -> pl.DataFrame:
    """Return ``episodes`` with ``domain`` and ``split`` (re)computed from the rules."""
    df = episodes.with_columns(domain_expr(rules.domains).alias("domain"))
    if df.height == 0:
        return df.with_columns(pl.lit("test").alias("split"))
    keys = _group_keys(df, rules.group_by)
    forced = (pl.col("domain") != "seen") | pl.col("source").is_in(list(rules.test_only_sources))
    groups = (df.select(keys.alias("key"), forced.alias("forced"))
              .group_by("key").agg(pl.col("forced").any()).sort("key"))
    free = groups.filter(~pl.col("forced"))["key"].to_list()
    if rules.method == "hash":
        u = _hash_unit(rules.seed, free)
        labels = np.where(u < rules.train, "train", np.where(u < rules.train + rules.val, "val", "test"))
    else:
        order = np.random.default_rng(rules.seed).permutation(len(free))
        n_train = int(round(rules.train * len(free)))
        n_val = int(round(rules.val * len(free)))
        labels = np.full(len(free), "test", dtype=object)
        labels[order[:n_train]] = "train"
        labels[order[n_train:n_train + n_val]] = "val"
    table = pl.DataFrame({"key": free, "split": [str(s) for s in labels]},
                         schema={"key": pl.String, "split": pl.String})
    split = (pl.DataFrame({"key": keys}).join(table, on="key", how="left", maintain_order="left")
             ["split"].fill_null("test"))
    return df.with_columns(split.alias("split"))
