"""MuJoCo push simulation: scenes, the Panda's controller, bin-averaged recording, datasets.

Names load lazily, so ``phypush_data.robot.kinematics`` (numpy only) can be used, e.g. by the
real-robot logger, without importing MuJoCo.

    from phypush_data.sim import simulate_push, PushConfig
    push = simulate_push(seed=0, push_id=17)           # exactly push 17 of `record sim --seed 0`
    push.ee.linear_velocity_mps[:, 1], push.header.labels.mass_kg

    from phypush_data.robot.kinematics import panda_kinematics
    p, quat_xyzw, v, w = panda_kinematics().ee_state(q, qd)   # EE pose and twist = J(q)·q̇
"""
from __future__ import annotations

import importlib

_EXPORTS = {
    "PushConfig": "push", "PushParams": "push", "SimulatedPush": "signals", "sample_push_params": "push",
    "simulate_push": "push", "simulate_pushes": "push",
    "SceneKind": "scene", "ContactMode": "scene", "load_scene": "scene",
    "GenerateConfig": "generate", "GenerateSummary": "generate",  # and generate.generate(): the
    # function shares its module's name, so import it from phypush_data.sim.generate
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'phypush_data.sim' has no attribute {name!r}")
    return getattr(importlib.import_module(f"phypush_data.sim.{module}"), name)
