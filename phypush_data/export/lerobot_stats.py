"""LeRobot v3 feature statistics: per episode (columns of meta/episodes) and for the whole export.

The stat names and shapes follow LeRobot's ``compute_stats`` (v0.6.1): ``min``, ``max``, ``mean``,
``std`` (population, ddof 0), ``count`` (frames, shape ``(1,)``) and the quantiles ``q01 q10 q50 q90
q99``, each a list with one value per feature dimension. The whole-dataset figures combine the
episodes exactly as LeRobot's ``aggregate_stats`` does (count-weighted means and quantiles, pooled
variance). Unknown values (a real push without a μ label) are NaN in the frames; they are left out
of the statistics, and an episode with no known value has NaN stats and no weight.
"""
from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np
import polars as pl

QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)
QUANTILE_KEYS = tuple(f"q{int(round(q * 100)):02d}" for q in QUANTILES)
STAT_KEYS = ("min", "max", "mean", "std", "count", *QUANTILE_KEYS)


def _dim_column(feature: str, dim: int) -> str:
    return f"__{feature}__{dim}"


def flat_columns(frame: pl.DataFrame, features: dict[str, int]) -> pl.DataFrame:
    """One float64 column per (feature, dimension), NaN turned into null so stats skip it."""
    cols = []
    for name, dims in features.items():
        for d in range(dims):
            src = pl.col(name).arr.get(d) if dims > 1 else pl.col(name)
            cols.append(src.cast(pl.Float64).fill_nan(None).alias(_dim_column(name, d)))
    return frame.select("episode_index", *cols)


def episode_stats(frame: pl.DataFrame, features: dict[str, int]) -> pl.DataFrame:
    """Per-episode stats of ``frame`` (one row per frame; ``features`` maps feature → dims) as
    LeRobot's flattened episode columns ``stats/<feature>/<stat>`` (lists of float64; count int64)."""
    flat = flat_columns(frame, features)
    aggs: list[pl.Expr] = [pl.len().cast(pl.Int64).alias("__frames")]
    for name, dims in features.items():
        for d in range(dims):
            c = pl.col(_dim_column(name, d))
            key = _dim_column(name, d)
            aggs += [c.min().alias(f"{key}min"), c.max().alias(f"{key}max"), c.mean().alias(f"{key}mean"),
                     c.std(ddof=0).alias(f"{key}std")]
            aggs += [c.quantile(q, "linear").alias(f"{key}{k}") for q, k in zip(QUANTILES, QUANTILE_KEYS)]
    grouped = flat.group_by("episode_index", maintain_order=True).agg(aggs)
    out = [pl.col("episode_index")]
    for name, dims in features.items():
        for stat in STAT_KEYS:
            if stat == "count":
                out.append(pl.concat_list(pl.col("__frames")).alias(f"stats/{name}/count"))
                continue
            parts = [pl.col(f"{_dim_column(name, d)}{stat}").cast(pl.Float64).fill_null(float("nan"))
                     for d in range(dims)]
            out.append(pl.concat_list(parts).alias(f"stats/{name}/{stat}"))
    return grouped.select(out)


def aggregate(per_episode: pl.DataFrame, features: dict[str, int]) -> dict[str, dict[str, list[Any]]]:
    """stats.json of the whole export from the per-episode columns (LeRobot's aggregation)."""
    out: dict[str, dict[str, list[Any]]] = {}
    for name, dims in features.items():
        col = {stat: np.asarray(per_episode[f"stats/{name}/{stat}"].to_list(), dtype=np.float64).reshape(-1, dims)
               if stat != "count" else np.asarray(per_episode[f"stats/{name}/count"].to_list(), dtype=np.float64)
               .reshape(-1, 1) for stat in STAT_KEYS}
        known = np.isfinite(col["mean"])
        weight = np.where(known, col["count"], 0.0)
        total = weight.sum(axis=0)
        with np.errstate(invalid="ignore", divide="ignore"):
            mean = (np.where(known, col["mean"], 0.0) * weight).sum(axis=0) / total
            var = ((np.where(known, col["std"], 0.0) ** 2 + (np.where(known, col["mean"], 0.0) - mean) ** 2)
                   * weight).sum(axis=0) / total
            stats: dict[str, np.ndarray] = {
                "min": np.where(total > 0, np.nanmin(np.where(known, col["min"], np.inf), axis=0), np.nan),
                "max": np.where(total > 0, np.nanmax(np.where(known, col["max"], -np.inf), axis=0), np.nan),
                "mean": mean, "std": np.sqrt(var)}
            for key in QUANTILE_KEYS:
                stats[key] = (np.where(known, col[key], 0.0) * weight).sum(axis=0) / total
        doc = {k: [_num(x) for x in v] for k, v in stats.items()}
        doc["count"] = [int(col["count"].sum())]
        out[name] = {k: doc[k] for k in STAT_KEYS}
    return out


def _num(x: float) -> float:
    """A plain float (NaN stays NaN: LeRobot writes it as such for a feature with no known value)."""
    x = float(x)
    return x if math.isfinite(x) else float("nan")


def feature_dims(features: dict[str, dict[str, Any]], names: Sequence[str]) -> dict[str, int]:
    return {n: int(features[n]["shape"][0]) for n in names}
