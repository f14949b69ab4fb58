"""A torch view of a dataset's windows (imported only by ``Dataset.torch``).

All windows live in a few contiguous tensors; a batch is one slice (sequential order) or one
``index_select`` (shuffled order), never a Python loop over samples. Three ways to batch:

- ``ds.loader(batch_size=4096, shuffle=True)``: the fastest (a sampler that yields whole index
  batches, no collation);
- ``DataLoader(ds, batch_size=64, shuffle=True, collate_fn=ds.collate)``: the standard loader,
  served by ``__getitems__``;
- ``ds[i]``: one window as a dict of tensors.
"""
from __future__ import annotations

from typing import Any, Iterator, Mapping

import numpy as np
import torch
from torch.utils.data import DataLoader, Sampler
from torch.utils.data import Dataset as TorchDataset
from torch.utils.data._utils.collate import default_collate

from phypush_data.errors import InputError

_TEXT = ("episode_id", "domain", "split")


class WindowTensorDataset(TorchDataset):
    """Windows as tensors. Items/batches are dicts: each window signal ``(B, L)`` (float32, bool
    masks), ``mass_kg``/``mu`` ``(B,)`` (NaN when unknown), ``has_truth`` ``(B,)`` and ``index``
    ``(B,)`` (row number; ``episode_ids[index]`` maps back to the push).

    Signals of one dtype share one ``(N, S, L)`` block, so a shuffled batch is one gather per
    dtype; the per-signal tensors of a batch are views into it. The gather is numpy's (serial):
    torch's parallel ``index_select`` collapses when the cores are shared with a training loop."""

    def __init__(self, arrays: Mapping[str, np.ndarray]):
        self.episode_ids: list[str] = list(arrays["episode_id"])
        self.domains: list[str] = list(arrays.get("domain", []))
        self.splits: list[str] = list(arrays.get("split", []))
        self._n = len(self.episode_ids)
        groups: dict[tuple[str, int], list[str]] = {}
        for name, a in arrays.items():
            if name not in _TEXT:
                groups.setdefault((np.asarray(a).dtype.str, np.ndim(a)), []).append(name)
        self._blocks: list[tuple[np.ndarray, list[str]]] = []
        for names in groups.values():
            block = np.ascontiguousarray(np.stack([np.asarray(arrays[k]) for k in names], axis=1))
            self._blocks.append((block, names))

    @property
    def tensors(self) -> dict[str, torch.Tensor]:
        """Every column over all rows (views into the blocks)."""
        return self._split(self._blocks_all())

    def _blocks_all(self) -> list[np.ndarray]:
        return [b for b, _ in self._blocks]

    def _split(self, blocks: list[np.ndarray]) -> dict[str, torch.Tensor]:
        out: dict[str, torch.Tensor] = {}
        for block, (_, names) in zip(blocks, self._blocks):
            t = torch.from_numpy(block)
            for j, name in enumerate(names):
                out[name] = t[:, j]
        return out

    def __len__(self) -> int:
        return self._n

    def _take(self, index: Any) -> dict[str, torch.Tensor]:
        if isinstance(index, slice):
            start, stop, step = index.indices(self._n)
            if step == 1:
                out = self._split([b[start:stop] for b in self._blocks_all()])
                out["index"] = torch.arange(start, stop)
                return out
            index = torch.arange(start, stop, step)
        idx = torch.as_tensor(index, dtype=torch.long)
        if idx.ndim != 1:
            raise IndexError(f"batch index must be 1-D, got shape {tuple(idx.shape)}")
        if idx.numel() and (int(idx.min()) < -self._n or int(idx.max()) >= self._n):
            raise IndexError(f"index out of range for {self._n} windows")
        idx = idx % max(self._n, 1)
        rows = idx.numpy()
        out = self._split([b[rows] for b in self._blocks_all()])
        out["index"] = idx
        return out

    def __getitem__(self, index: Any) -> dict[str, torch.Tensor]:
        if isinstance(index, (int, np.integer)) or (isinstance(index, torch.Tensor) and index.ndim == 0):
            i = int(index)
            if not -self._n <= i < self._n:
                raise IndexError(f"window {i} out of range for {self._n} windows")
            i %= self._n
            out = self._split([b[i: i + 1] for b in self._blocks_all()])
            out = {k: v[0] for k, v in out.items()}
            out["index"] = torch.tensor(i)
            return out
        return self._take(index)

    def __getitems__(self, indices: list[int]) -> dict[str, torch.Tensor]:
        n = len(indices)
        if n and indices[-1] - indices[0] == n - 1 and indices == list(range(indices[0], indices[0] + n)):
            return self._take(slice(indices[0], indices[0] + n))  # contiguous: views, no copy
        return self._take(indices)

    @staticmethod
    def collate(batch: Any) -> Any:
        """``collate_fn`` for DataLoader: batches from ``__getitems__`` are already collated."""
        return batch if isinstance(batch, dict) else default_collate(batch)

    def loader(self, batch_size: int = 64, *, shuffle: bool = False, drop_last: bool = False,
               seed: int | None = None, **kwargs: Any) -> DataLoader:
        """A DataLoader whose sampler yields whole batches (the fast path)."""
        sampler = BatchIndexSampler(self._n, batch_size, shuffle=shuffle, drop_last=drop_last, seed=seed)
        return DataLoader(self, batch_size=None, sampler=sampler, **kwargs)


class BatchIndexSampler(Sampler):
    """Yields one index batch at a time: slices in order, or chunks of a seeded permutation."""

    def __init__(self, n: int, batch_size: int, *, shuffle: bool = False, drop_last: bool = False,
                 seed: int | None = None):
        if batch_size < 1:
            raise InputError(f"batch_size must be ≥ 1, got {batch_size}")
        self.n, self.batch_size, self.shuffle, self.drop_last = n, batch_size, shuffle, drop_last
        self.generator = torch.Generator()
        self.generator.manual_seed(seed if seed is not None else int(torch.empty((), dtype=torch.int64).random_()))

    def __len__(self) -> int:
        return self.n // self.batch_size if self.drop_last else -(-self.n // self.batch_size)

    def __iter__(self) -> Iterator[Any]:
        stop = (self.n // self.batch_size) * self.batch_size if self.drop_last else self.n
        if not self.shuffle:
            for start in range(0, stop, self.batch_size):
                yield slice(start, min(start + self.batch_size, stop))
            return
        order = torch.randperm(self.n, generator=self.generator)
        for start in range(0, stop, self.batch_size):
            yield order[start: min(start + self.batch_size, stop)]
