"""Shared, cached simulation runs for the sim tests (each scene/mode batch runs once per process)."""
from __future__ import annotations

import functools

from phypush_data.sim.push import PushConfig, PushParams, simulate_pushes
from phypush_data.sim.scene import ContactMode, SceneKind

# Corners of the default (m, μ) range plus two interior points.
CORNERS = ((0.2, 0.15), (0.2, 0.7), (3.0, 0.15), (3.0, 0.7), (1.0, 0.4), (1.6, 0.55))
MODES = [(s, c) for s in SceneKind for c in ContactMode]
MODE_IDS = [f"{s.value}-{c.value}" for s, c in MODES]

# window layout shared with the converter: [contact − 3, contact + 57), halves of 30
PRE, HALF = 3, 30


@functools.cache
def corner_pushes(scene: SceneKind, contact: ContactMode, pusher_mu: float | None = None):
    config = PushConfig(scene=scene, contact=contact, pusher_mu=pusher_mu)
    params = [PushParams(i, m, mu) for i, (m, mu) in enumerate(CORNERS)]
    return simulate_pushes(config, params, seed=None, nthread=2)


def window(push) -> tuple[slice, slice]:
    """(transient, steady) halves of the model window of a push."""
    start = push.contact_index - PRE
    return slice(start, start + HALF), slice(start + HALF, start + 2 * HALF)


def with_command_step(monkeypatch, at_sample: int, factor: float = 1.3) -> None:
    """From the command computed at sample ``at_sample`` on, every joint-speed command × factor."""
    import phypush_data.sim.push as push_module

    original = push_module.joint_velocity_command
    calls = {"n": 0}

    def stepped(*args, **kwargs):
        cmd, twist = original(*args, **kwargs)
        k, calls["n"] = calls["n"], calls["n"] + 1
        return (cmd * factor if k >= at_sample else cmd), twist

    monkeypatch.setattr(push_module, "joint_velocity_command", stepped)
