"""Domains and grouped, seeded splits."""
from __future__ import annotations

import polars as pl
import pytest

from phypush_data.dataset.splits import DomainRanges, SplitRules, assign
from phypush_data.errors import InputError


def frame(n=2000, seed=0, source="sim"):
    import numpy as np

    rng = np.random.default_rng(seed)
    return pl.DataFrame({"episode_id": [f"e{seed}-{i:05d}" for i in range(n)],
                         "mass_kg": rng.uniform(0.2, 3.0, n), "mu": rng.uniform(0.15, 0.7, n),
                         "source": [source] * n, "object": [f"obj{i % 37}" for i in range(n)],
                         "surface": ["table"] * n})


def test_domain_boundaries_are_closed_and_unknown_is_explicit():
    df = pl.DataFrame({"episode_id": list("abcdefg"), "source": ["sim"] * 7,
                       "mass_kg": [0.2, 2.0, 2.0001, 1.0, 2.5, None, 0.1],
                       "mu": [0.15, 0.5, 0.3, 0.5001, 0.6, 0.3, 0.3]})
    out = assign(df, SplitRules())
    assert out["domain"].to_list() == ["seen", "seen", "ood_m", "ood_mu", "ood_m_mu", "unknown", "ood_m"]
    assert out.filter(pl.col("domain") != "seen")["split"].unique().to_list() == ["test"]


def test_hash_split_is_reproducible_and_stable_when_appending():
    rules = SplitRules(seed=42)
    a = assign(frame(), rules)
    assert a.equals(assign(frame(), rules))
    grown = assign(pl.concat([frame(), frame(seed=1)]), rules)
    assert grown.head(a.height)["split"].equals(a["split"])
    seen = a.filter(pl.col("domain") == "seen")
    frac = seen.group_by("split").len().with_columns(pl.col("len") / seen.height)
    got = dict(zip(frac["split"], frac["len"]))
    assert got["train"] == pytest.approx(0.72, abs=0.05) and got["test"] == pytest.approx(0.2, abs=0.05)
    assert not assign(frame(), SplitRules(seed=43))["split"].equals(a["split"])


def test_shuffle_split_gives_exact_proportions():
    rules = SplitRules(seed=1, train=0.5, val=0.25, test=0.25, method="shuffle")
    out = assign(frame(), rules)
    seen = out.filter(pl.col("domain") == "seen")
    counts = dict(zip(*seen.group_by("split").len().to_dict(as_series=False).values()))
    n = seen.height
    assert counts["train"] == round(0.5 * n) and counts["val"] == round(0.25 * n)


def test_groups_never_span_splits():
    rules = SplitRules(group_by=("object",))
    out = assign(frame(), rules)
    per_group = out.group_by("object").agg(pl.col("split").n_unique())
    assert per_group["split"].max() == 1
    # an object with one OOD push goes to test whole (no train push shares its group with a test push)
    assert set(out.filter(pl.col("object") == "obj0")["split"]) == {"test"}


def test_test_only_sources():
    out = assign(frame(200, source="real"), SplitRules())
    assert out["split"].unique().to_list() == ["test"]
    out = assign(frame(200, source="real"), SplitRules(test_only_sources=()))
    assert "train" in set(out["split"])


def test_rules_round_trip_and_reject_typos():
    r = SplitRules(seed=5, domains=DomainRanges((0.1, 1.5), (0.2, 0.4)), group_by=("object", "surface"))
    assert SplitRules.from_dict(r.to_dict()) == r
    with pytest.raises(InputError, match="unknown split rule"):
        SplitRules.from_dict({"seeds": 1})
    with pytest.raises(InputError):
        SplitRules(train=0.5, val=0.5, test=0.5)
    with pytest.raises(InputError):
        DomainRanges((2.0, 1.0))
    with pytest.raises(InputError, match="not episode columns"):
        assign(frame(10), SplitRules(group_by=("lab",)))
