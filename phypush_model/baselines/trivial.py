"""Trivial references: what a table's numbers must beat.

- ``mean``: predict the training-set mean mass and mu for every push (uses no input at all).
- ``range``: an *oracle* that predicts the true label clipped to the training range. It is
  the best any estimator that cannot extrapolate past its training labels can do; on D_OOD^m
  (m in (2, 3] kg, training max 2 kg) it scores about 0.206 NRMSE for mass.
"""
from __future__ import annotations

import numpy as np

from phypush_model.data import WindowSet


class MeanBaseline:
    name = "mean"
    input_kind = "none (training mean)"

    def __init__(self) -> None:
        self.mass_kg = float("nan")
        self.mu = float("nan")

    def fit(self, train: WindowSet) -> MeanBaseline:
        mass_kg, mu = train.labels()
        self.mass_kg, self.mu = float(np.nanmean(mass_kg)), float(np.nanmean(mu))
        return self

    def predict(self, ws: WindowSet) -> tuple[np.ndarray, np.ndarray]:
        return np.full(ws.n, self.mass_kg), np.full(ws.n, self.mu)


class ClippedRangeBaseline:
    name = "range"
    input_kind = "oracle (true label clipped to the training range)"

    def __init__(self) -> None:
        self.mass_range_kg = (float("nan"), float("nan"))
        self.mu_range = (float("nan"), float("nan"))

    def fit(self, train: WindowSet) -> ClippedRangeBaseline:
        mass_kg, mu = train.labels()
        self.mass_range_kg = (float(np.nanmin(mass_kg)), float(np.nanmax(mass_kg)))
        self.mu_range = (float(np.nanmin(mu)), float(np.nanmax(mu)))
        return self

    def predict(self, ws: WindowSet) -> tuple[np.ndarray, np.ndarray]:
        mass_kg, mu = ws.labels()
        return np.clip(mass_kg, *self.mass_range_kg), np.clip(mu, *self.mu_range)
