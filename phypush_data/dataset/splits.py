"""Domains (seen / OOD by label ranges) and train/val/test splits grouped by push.

Lives in ``dataset`` (not ``convert``) because ``merge`` re-derives splits and ``dataset`` never
imports ``convert``. Rules are plain frozen dataclasses stored in meta/info.json.

- Domain: ``seen`` when mass and μ are both inside their seen ranges; ``ood_m`` / ``ood_mu`` /
  ``ood_m_mu`` when one or both are outside; ``unknown`` when a label is missing.
- Split: only seen-domain pushes from sources that are not test-only are split into
  train/val/test; everything else is ``test``. Splitting is by group, so no sample of one push —
  or one group — is in two splits. The grouping rule: simulated (and every non-real) push by
  ``group_by`` (default: the push, its episode id); a real push by ``real_group_by`` (default:
  its condition, object + mass + surface, so one condition never straddles two splits). Rules
  stored without ``real_group_by`` (formats 1.0/1.1) group real pushes by ``group_by`` as they did.
  The split of a group depends only on the seed and the group key (``hash``). ``hash`` (default) gives each group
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
REAL_GROUP_BY = ("object", "mass_kg", "surface")  # one real condition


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
    # None: real pushes group by ``group_by`` (the rule of formats 1.0/1.1)
    real_group_by: tuple[str, ...] | None = REAL_GROUP_BY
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
        if self.real_group_by is not None and not self.real_group_by:
            raise InputError("split real_group_by needs at least one column (e.g. object, mass_kg, surface)")

    def to_dict(self) -> dict[str, Any]:
        d = {"seed": self.seed, "fractions": {"train": self.train, "val": self.val, "test": self.test},
             "group_by": list(self.group_by), "method": self.method,
             "test_only_sources": list(self.test_only_sources), "domains": self.domains.to_dict()}
        if self.real_group_by is not None:  # absent: the 1.0/1.1 rule (an old dataset's dict stays as it was)
            d["real_group_by"] = list(self.real_group_by)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any], *, stored: bool = False) -> "SplitRules":
        """Build from the info.json / config-file form; unknown keys are an error (typos).
        ``stored``: ``d`` is a dataset's info.json rules, where a missing ``real_group_by`` means
        the 1.0/1.1 rule; in a config file it means the default."""
        if not isinstance(d, dict) or not isinstance(d.get("fractions", {}), dict):
            raise InputError(f"split rules must be a table with a 'fractions' table, got {d!r}"[:200])
        known = {"seed", "fractions", "group_by", "real_group_by", "method", "test_only_sources", "domains"}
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
                       real_group_by=_real_group_by(d) if stored or "real_group_by" in d else REAL_GROUP_BY,
                       method=d.get("method", base.method),
                       test_only_sources=tuple(str(s) for s in d.get("test_only_sources", base.test_only_sources)),
                       domains=DomainRanges.from_dict(d.get("domains", {})))
        except (TypeError, ValueError) as exc:
            raise InputError(f"bad split rules ({exc})") from None


def _real_group_by(d: dict[str, Any]) -> tuple[str, ...] | None:
    """Stored rules without the key are a 1.0/1.1 dataset's (real pushes grouped like the others);
    an explicit null asks for that rule too."""
    if "real_group_by" not in d or d["real_group_by"] is None:
        return None
    return tuple(str(c) for c in d["real_group_by"])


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


def _key_expr(df: pl.DataFrame, group_by: tuple[str, ...], name: str) -> pl.Expr:
    missing = [c for c in group_by if c not in df.columns]
    if missing:
        raise InputError(f"split {name} column(s) {missing} are not episode columns")
    parts = [pl.col(c).cast(pl.String).fill_null("<null>") for c in group_by]
    return pl.concat_str(parts, separator="\x1f")


def _group_keys(df: pl.DataFrame, rules: "SplitRules") -> pl.Series:
    """Each episode's group key. Real groups are prefixed so a condition's key can never equal a
    simulated push's key."""
    key = _key_expr(df, rules.group_by, "group_by")
    if rules.real_group_by is not None and bool((df["source"] == "real").any()):
        real = pl.concat_str([pl.lit("real\x1d"), _key_expr(df, rules.real_group_by, "real_group_by")])
        key = pl.when(pl.col("source") == "real").then(real).otherwise(key)
    return df.select(key.alias("key"))["key"]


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
    keys = _group_keys(df, rules)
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
