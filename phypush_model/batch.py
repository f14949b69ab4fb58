"""Tensor containers shared by the losses, the training loop and the evaluation.

``WindowBatch`` holds N aligned 60-sample windows: the model input (EE velocity) and, for
simulated data, the recorded object signals the physics losses need. Signals that a dataset
does not have (real pushes) are ``None``.
"""
from __future__ import annotations

from typing import NamedTuple

import torch

SIGNAL_COLUMNS: tuple[str, ...] = ("a_obj_mps2", "v_obj_mps", "f_push_n", "f_net_n", "f_fric_n",
                                   "f_norm_n")


class WindowBatch(NamedTuple):
    velocity_mps: torch.Tensor  # (N, T) EE velocity along the push axis, the model input
    mass_kg: torch.Tensor  # (N,) label, NaN when unknown
    mu: torch.Tensor  # (N,) label, NaN when unknown
    a_obj_mps2: torch.Tensor | None = None  # (N, T) object acceleration (10 ms bin average)
    v_obj_mps: torch.Tensor | None = None  # (N, T) object velocity
    f_push_n: torch.Tensor | None = None  # (N, T) pusher force on the object, push direction
    f_net_n: torch.Tensor | None = None  # (N, T) net horizontal force on the object
    f_fric_n: torch.Tensor | None = None  # (N, T) magnitude of the table's tangential force
    f_norm_n: torch.Tensor | None = None  # (N, T) table normal force

    @property
    def n(self) -> int:
        """Number of windows (``len()`` stays the tuple's field count)."""
        return int(self.velocity_mps.shape[0])

    @property
    def has_forces(self) -> bool:
        return all(getattr(self, c) is not None for c in SIGNAL_COLUMNS)

    def select(self, index: torch.Tensor | slice) -> WindowBatch:
        """Rows ``index`` of every tensor (an index tensor or a slice)."""
        return WindowBatch(*(None if t is None else t[index] for t in self))

    def to(self, device: torch.device | str) -> WindowBatch:
        return WindowBatch(*(None if t is None else t.to(device, non_blocking=True) for t in self))
