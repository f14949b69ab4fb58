"""Per-feature statistics (meta/stats.json): count, nulls, min, max, mean, std, quantiles.

Summaries are mergeable (moments by Chan's parallel formula), so each conversion worker
summarises the rows it wrote and the main process merges them in a fixed order: the result does
not depend on how many processes ran. Quantiles come from a deterministic subsample (every
``SUBSAMPLE_STRIDE``-th value of each column chunk), which stats.json states.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Iterable, Mapping

import numpy as np
import pyarrow as pa

QUANTILES = (0.01, 0.05, 0.25, 0.5, 0.75, 0.95, 0.99)
SUBSAMPLE_STRIDE = 8


@dataclass
class Summary:
    count: int = 0
    null_count: int = 0
    mean: float = 0.0
    m2: float = 0.0
    min: float = math.inf
    max: float = -math.inf
    sample: np.ndarray = None  # type: ignore[assignment]

    def __post_init__(self) -> None:
        if self.sample is None:
            self.sample = np.empty(0)

    @classmethod
    def of(cls, values: np.ndarray, null_count: int = 0) -> "Summary":
        x = np.asarray(values, dtype=np.float64).ravel()
        finite = x[np.isfinite(x)]
        nulls = null_count + (len(x) - len(finite))
        if finite.size == 0:
            return cls(null_count=nulls)
        mean = float(finite.mean())
        return cls(count=int(finite.size), null_count=nulls, mean=mean,
                   m2=float(((finite - mean) ** 2).sum()), min=float(finite.min()), max=float(finite.max()),
                   sample=finite[::SUBSAMPLE_STRIDE].copy())

    def merge(self, other: "Summary") -> "Summary":
        if other.count == 0:
            return Summary(self.count, self.null_count + other.null_count, self.mean, self.m2, self.min,
                           self.max, self.sample)
        if self.count == 0:
            return Summary(other.count, self.null_count + other.null_count, other.mean, other.m2, other.min,
                           other.max, other.sample)
        n = self.count + other.count
        delta = other.mean - self.mean
        mean = self.mean + delta * other.count / n
        m2 = self.m2 + other.m2 + delta * delta * self.count * other.count / n
        return Summary(n, self.null_count + other.null_count, mean, m2, min(self.min, other.min),
                       max(self.max, other.max), np.concatenate([self.sample, other.sample]))

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"count": self.count, "null_count": self.null_count}
        if self.count == 0:
            out.update(min=None, max=None, mean=None, std=None, quantiles=None)
            return out
        q = np.quantile(self.sample, QUANTILES) if self.sample.size else np.full(len(QUANTILES), np.nan)
        out.update(min=_num(self.min), max=_num(self.max), mean=_num(self.mean),
                   std=_num(math.sqrt(self.m2 / self.count)),
                   quantiles={f"q{round(p * 100):02d}": _num(v) for p, v in zip(QUANTILES, q)})
        return out


def _num(x: float) -> float | None:
    x = float(x)
    return float(f"{x:.12g}") if math.isfinite(x) else None


def _column_values(col: pa.ChunkedArray | pa.Array) -> tuple[np.ndarray, int]:
    """Numeric values of a (possibly fixed-size-list) column as float64, plus its null count."""
    arr = col.combine_chunks() if isinstance(col, pa.ChunkedArray) else col
    nulls = 0
    while pa.types.is_fixed_size_list(arr.type) or pa.types.is_list(arr.type):
        size = arr.type.list_size if pa.types.is_fixed_size_list(arr.type) else None
        nulls += arr.null_count * (size or 0)
        arr = arr.flatten()
    nulls += arr.null_count
    if pa.types.is_boolean(arr.type):
        values = np.asarray(arr.drop_null().to_numpy(zero_copy_only=False), dtype=np.float64)
    else:
        values = arr.drop_null().to_numpy(zero_copy_only=False).astype(np.float64)
    return values, nulls


def is_numeric(dtype: pa.DataType) -> bool:
    while pa.types.is_fixed_size_list(dtype) or pa.types.is_list(dtype):
        dtype = dtype.value_type
    return pa.types.is_floating(dtype) or pa.types.is_integer(dtype) or pa.types.is_boolean(dtype)


def summarize(table: pa.Table, columns: Iterable[str] | None = None) -> dict[str, Summary]:
    names = list(columns) if columns is not None else [f.name for f in table.schema if is_numeric(f.type)]
    out = {}
    for name in names:
        values, nulls = _column_values(table.column(name))
        out[name] = Summary.of(values, nulls)
    return out


def merge_all(parts: Iterable[Mapping[str, Summary]]) -> dict[str, Summary]:
    total: dict[str, Summary] = {}
    for part in parts:
        for name, s in part.items():
            total[name] = total[name].merge(s) if name in total else s
    return total


def stats_document(tables: Mapping[str, Mapping[str, Summary]]) -> dict[str, Any]:
    """The meta/stats.json document: ``{table: {feature: stats}}`` plus how it was computed."""
    doc: dict[str, Any] = {"_about": {
        "std": "population std", "quantiles": list(QUANTILES),
        "quantile_method": f"linear interpolation over every {SUBSAMPLE_STRIDE}th value per written block",
        "booleans": "mean = fraction true", "lists": "statistics over all elements"}}
    for table, features in tables.items():
        doc[table] = {name: features[name].to_dict() for name in sorted(features)}
    return doc
