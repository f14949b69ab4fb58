"""Simulated traces at exactly a condition's labels, for a robot profile.

Each requested (mass, μ, speed) is simulated ``phases`` times with the cube shifted along the push
axis by evenly spaced fractions of one 10 ms sample of travel, so the contacts fall at evenly
spaced phases of the sampling clock (a real push hits at a random phase; the mean over phases is
what a mean over real pushes converges to). Every simulated push then goes through the same
``TraceRule`` as a real one. All requests of one speed share one ``mujoco.batch.Batch``, so a
whole calibration step is one call; results do not depend on the thread count.

With a noise model and ``noise_draws`` > 0, each simulated push is also cut ``noise_draws`` times
with the real arm's sensor noise added, the window re-found on every noisy copy, as it is on a
real push: at σ ≈ 2 mm/s the noise moves the most negative acceleration between the 2–3 samples of
the impact's drop, and that jitter (and the noise the choice selects) is part of a real mean
trace's shape. The draws are a pure function of (seed, labels, phase), so a fit sees one fixed
objective and a condition gets the same draws whichever others share the call.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from phypush_data.calibrate.traces import TraceRule, cut_trace
from phypush_data.window import WindowError
from phypush_data.errors import InputError

CUBE_EDGE_TOLERANCE_M = 0.002


@dataclass(frozen=True)
class SimRequest:
    mass_kg: float
    mu: float
    speed_mps: float


@dataclass(frozen=True)
class SimTraces:
    traces_mps: np.ndarray  # (k, rule.length) of the pushes that made a valid trace
    failed: tuple[str, ...]  # why the others did not


def check_geometry(name: str, edges_m: Sequence[float]) -> None:
    """The simulated cube is the MJCF's: a condition on another object cannot be simulated."""
    from phypush_data.sim.scene import ContactMode, SceneKind, load_scene

    sim_edges = load_scene(SceneKind.PANDA, ContactMode.CONTACT).cube_edges_m
    if len(edges_m) != 3 or any(abs(a - b) > CUBE_EDGE_TOLERANCE_M for a, b in zip(sorted(edges_m), sorted(sim_edges))):
        raise InputError(f"condition {name}: the object's edges {tuple(edges_m)} m are not the simulated cube's "
                         f"{sim_edges} m; calibrate on pushes of that cube")


def _noise(noise, draws: int, n: int, request: SimRequest, phase: int, seed: int) -> np.ndarray:
    key = [int(seed), int(round(request.mass_kg * 1e6)), int(round(request.mu * 1e6)),
           int(round(request.speed_mps * 1e6)), int(phase)]
    return noise.sample(np.random.default_rng(np.random.SeedSequence(key)), draws, n)


def simulate_traces(profile, requests: Sequence[SimRequest], *, phases: int, rule: TraceRule = TraceRule(),
                    nthread: int = 0, noise=None, noise_draws: int = 0, seed: int = 0) -> list[SimTraces]:
    """One ``SimTraces`` per request (see the module doc); ``noise``: a ``noise.NoiseModel``."""
    from phypush_data.sim.push import SAMPLE_PERIOD_S, PushConfig, PushParams, simulate_pushes

    if phases < 1:
        raise InputError(f"phases must be ≥ 1, got {phases}")
    out: list[SimTraces | None] = [None] * len(requests)
    speed_scale = float(profile.get("speed_scale"))
    for speed in sorted({r.speed_mps for r in requests}):
        idx = [i for i, r in enumerate(requests) if r.speed_mps == speed]
        masses = [requests[i].mass_kg for i in idx]
        mus = [requests[i].mu for i in idx]
        config = PushConfig(profile=profile, speed_mps=speed, mass_range_kg=(min(masses), max(masses)),
                            mu_range=(min(mus), max(mus)), phase_jitter=False)
        step_m = speed * speed_scale * SAMPLE_PERIOD_S
        params = [PushParams(push_id=k * phases + p, mass_kg=requests[i].mass_kg, mu=requests[i].mu,
                             cube_offset_m=step_m * p / phases)
                  for k, i in enumerate(idx) for p in range(phases)]
        pushes = simulate_pushes(config, params, nthread=nthread)
        for k, i in enumerate(idx):
            traces, failed = [], []
            for p, push in enumerate(pushes[k * phases:(k + 1) * phases]):
                if not push.ok:
                    failed.append(push.failure_reason)
                    continue
                v = push.ee.linear_velocity_mps @ np.asarray(push.header.direction, dtype=np.float64)
                copies = [v] if noise is None or noise_draws < 1 else \
                    v + _noise(noise, noise_draws, len(v), requests[i], p, seed)
                for copy in copies:
                    try:
                        traces.append(cut_trace(copy, rule).values_mps)
                    except WindowError as exc:
                        failed.append(f"{exc.reason}: {exc}")
            arr = np.array(traces) if traces else np.empty((0, rule.length))
            out[i] = SimTraces(arr, tuple(failed))
    return out  # type: ignore[return-value]
