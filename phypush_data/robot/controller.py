"""The 100 Hz Cartesian velocity controller of the simulated Panda (pure numpy, batched).

The real robot (facts §2) sends q̇_d = J⁺·v_des every 10 ms to panda-py's integrated-velocity joint
impedance. In simulation that impedance is MuJoCo's ``intvelocity`` actuator (gains in
``assets/panda.xml``), so only this outer step runs in Python, once per 10 ms for a whole batch.

The twist sent is the push velocity along the push axis plus proportional feedback on everything
else: the position across the push axis (height and lateral offset) and the orientation, so the
EE neither drifts nor tilts and cannot tip the cube (a velocity servo without it lets the push
moment lift the hand by up to 60 mm, facts §3). Because the impedance integrates q̇_d into the joint
set-point, this proportional outer loop has integral action at the joints and drives the
steady-state offset to zero.

Gains, and why:
- ``position_per_s = orientation_per_s = 1 /s`` (a 1 s correction time constant). The joint
  impedance already integrates the command at the measured pose, so the EE stays near its line even
  without feedback (1.7 mm, 1.7° worst case over a push in the corners of the (m, μ) range); the
  feedback removes what accumulates over longer pushes and holds heavy pushes to 1.5 mm, 1.5°
  (measured). Stronger feedback holds slightly tighter but fights the transient tilt of the hand
  at impact and slows the speed's recovery: at 5 /s the half-recovery time is 10-20 % longer than
  the real robot's, and 20 /s oscillates at the 100 Hz update. The gains were calibrated together
  with the joint friction against the real pushes (benchmarks/calibration.py).
- No feedback along the push axis: like the real robot, the command there is the plain speed.
- ``damping_m``: Tikhonov term of the pseudo-inverse (J⁺ = Jᵀ (J Jᵀ + λ² I)⁻¹), 1 mm: negligible
  next to the Panda's singular values in the push pose (≥ 0.1 m), it only guards near singularities.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from phypush_data.robot.kinematics import rotation_error_vector

# Joints whose steady speed is below this get no dry-friction term in the steady start (their
# friction force is undetermined between ±frictionloss).
_STICKING_RADPS = 1e-3


@dataclass(frozen=True)
class CartesianGains:
    position_per_s: float = 1.0  # feedback on the EE position across the push axis
    orientation_per_s: float = 1.0  # feedback on the EE orientation
    damping_m: float = 1e-3  # λ of the damped pseudo-inverse

    def to_dict(self) -> dict[str, float]:
        return {"position_per_s": self.position_per_s, "orientation_per_s": self.orientation_per_s,
                "damping_m": self.damping_m}


def damped_pseudo_inverse_apply(jac: np.ndarray, twist: np.ndarray, damping_m: float) -> np.ndarray:
    """q̇ = Jᵀ (J Jᵀ + λ² I)⁻¹ · twist for batches: jac (..., 6, n), twist (..., 6) → (..., n).

    Solved per matrix (no batch-wide reductions), so a push's result never depends on which other
    pushes share its batch."""
    jt = np.swapaxes(jac, -1, -2)
    gram = jac @ jt + (damping_m ** 2) * np.eye(jac.shape[-2])
    return (jt @ np.linalg.solve(gram, twist[..., None]))[..., 0]


def cartesian_twist_command(p_m: np.ndarray, rot: np.ndarray, p_ref_m: np.ndarray, rot_ref: np.ndarray,
                            v_push_mps: np.ndarray, direction: np.ndarray, gains: CartesianGains) -> np.ndarray:
    """Commanded EE twist (..., 6) = [linear m/s, angular rad/s], world frame.

    ``v_push_mps`` (...,) is the speed along the unit ``direction``; feedback acts only across it."""
    d = np.asarray(direction, dtype=np.float64)
    err = np.asarray(p_ref_m) - p_m
    err_across = err - (err @ d)[..., None] * d
    linear = np.asarray(v_push_mps)[..., None] * d + gains.position_per_s * err_across
    angular = gains.orientation_per_s * rotation_error_vector(rot_ref, rot)
    return np.concatenate([linear, angular], axis=-1)


def joint_velocity_command(jac: np.ndarray, p_m: np.ndarray, rot: np.ndarray, p_ref_m: np.ndarray,
                           rot_ref: np.ndarray, v_push_mps: np.ndarray, direction: np.ndarray,
                           gains: CartesianGains) -> tuple[np.ndarray, np.ndarray]:
    """One controller step: (q̇_d (..., n) rad/s, commanded twist (..., 6))."""
    twist = cartesian_twist_command(p_m, rot, p_ref_m, rot_ref, v_push_mps, direction, gains)
    return damped_pseudo_inverse_apply(jac, twist, gains.damping_m), twist


def steady_motion_start(q0: np.ndarray, jac0: np.ndarray, twist: np.ndarray, *, kp: np.ndarray,
                        kv: np.ndarray, damping: np.ndarray, frictionloss: np.ndarray,
                        damping_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Joint speeds and impedance set-point of an arm already moving steadily with ``twist``.

    The real robot starts 3.7 s before contact and is in steady motion when it touches the cube.
    Simulating that run-up would triple the cost of a push, so a push starts in the steady state
    instead: q̇ = J⁺·twist, and the set-point leads q by the lag that balances the joint's own
    damping and dry friction, kp (q_d − q) = (kv + damping)·q̇ + frictionloss·sign(q̇).
    Returns (q̇0, q_d0)."""
    qd0 = damped_pseudo_inverse_apply(jac0, twist, damping_m)
    moving = np.abs(qd0) > _STICKING_RADPS
    torque = (kv + damping) * qd0 + np.where(moving, frictionloss * np.sign(qd0), 0.0)
    return qd0, q0 + torque / kp
