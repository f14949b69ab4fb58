"""MORRF: the multi-output random-forest baseline (Mavrakis et al. 2020), as the PhyPush authors
re-implemented it for a translational push.

PRIVILEGED INPUT: it reads the push force and the object velocity besides the EE velocity,
signals a force-sensor-free robot does not have. Every table that lists it says so.

Features (27, unscaled): for each of push force, object velocity and EE velocity over the
60-sample window, three consecutive 20-sample segments, and per segment the mean, the
population std and the RMS. Model: scikit-learn ``MultiOutputRegressor`` of
``RandomForestRegressor(n_estimators=100, max_depth=30, random_state=42)``, i.e. two
independent forests (mass, mu). A forest cannot predict outside its training labels.
"""
from __future__ import annotations

from typing import Literal

import numpy as np

from phypush_data.errors import InputError
from phypush_model.data import SAMPLE_PERIOD_S, WindowSet

N_SEGMENTS = 3


def segment_features(signal: np.ndarray, n_segments: int = N_SEGMENTS) -> np.ndarray:
    """(N, T) -> (N, 3 * n_segments): per segment mean, population std, RMS."""
    n, t = signal.shape
    seg = signal[:, : (t // n_segments) * n_segments].reshape(n, n_segments, t // n_segments)
    stats = np.stack([seg.mean(axis=2), seg.std(axis=2), np.sqrt((seg ** 2).mean(axis=2))], axis=2)
    return stats.reshape(n, -1)


def morrf_features(f_push_n: np.ndarray, v_obj_mps: np.ndarray, v_ee_mps: np.ndarray) -> np.ndarray:
    """The 27 MORRF features of N windows."""
    return np.concatenate([segment_features(np.asarray(x, dtype=np.float64))
                           for x in (f_push_n, v_obj_mps, v_ee_mps)], axis=1)


class MorrfBaseline:
    name = "morrf"
    input_kind = "privileged (push force + object velocity + EE velocity)"

    def __init__(self, *, n_estimators: int = 100, max_depth: int = 30, random_state: int = 42,
                 object_velocity: Literal["integrated", "recorded"] = "integrated",
                 n_jobs: int | None = -1):
        """``object_velocity="integrated"`` integrates a_obj over the window like the
        authors' code; ``"recorded"`` uses the simulator's object velocity."""
        self.n_estimators, self.max_depth, self.random_state = n_estimators, max_depth, random_state
        self.object_velocity = object_velocity
        self.n_jobs = n_jobs
        self.model = None

    def features(self, ws: WindowSet) -> np.ndarray:
        f_push = ws.signal("f_push_n")
        if f_push is None:
            raise InputError("MORRF needs the recorded push force and object motion (simulated data)")
        if self.object_velocity == "integrated":
            v_obj = np.cumsum(ws.signal("a_obj_mps2"), axis=1) * SAMPLE_PERIOD_S
        else:
            v_obj = ws.signal("v_obj_mps")
        return morrf_features(f_push, v_obj, ws.signal("velocity_mps"))

    def fit(self, train: WindowSet) -> MorrfBaseline:
        from sklearn.ensemble import RandomForestRegressor
        from sklearn.multioutput import MultiOutputRegressor

        forest = RandomForestRegressor(n_estimators=self.n_estimators, max_depth=self.max_depth,
                                       random_state=self.random_state, n_jobs=self.n_jobs)
        self.model = MultiOutputRegressor(forest)
        mass_kg, mu = train.labels()
        self.model.fit(self.features(train), np.stack([mass_kg, mu], axis=1))
        return self

    def predict(self, ws: WindowSet) -> tuple[np.ndarray, np.ndarray]:
        if self.model is None:
            raise RuntimeError("MorrfBaseline.predict before fit")
        y = self.model.predict(self.features(ws))
        return y[:, 0], y[:, 1]
