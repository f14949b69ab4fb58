"""A training-free estimator from the EE velocity alone, through a model of the controller.

1-D effective model: the pusher is an effective mass M driven by an impedance (stiffness K_p,
damping K_d on the measured velocity) toward a reference integrated from the command v_ref.
In steady free motion the controller force is zero; relative to that state

    F_ctrl(t) = K_p E1(t) + K_d e(t),    e = v_ref - v,   E1 = integral of e (position lag)

and the pusher's momentum balance M dv/dt = F_ctrl - F_contact gives the contact force from
the velocity deviation alone, as the impulse delivered since the last pre-contact sample

    J(t) = K_p E2(t) + K_d E1(t) + M e(t),      E2 = integral of E1,
    F_k  = (J_k - J_{k-1}) / dt                 (mean contact force of sample period k).

Two parts of the window, two least-squares fits per push (vectorised over pushes):

- steady sliding (second half): the box hardly accelerates, so the contact force is the
  friction force: c = mu m g = mean (F_k - m a_k).
- transient (the first samples after the impact): the box's momentum balance since contact,
  J_k - c (t_k - t_c) = m v_k (box moving with the pusher), gives m by least squares; t_c is
  the contact instant inside the window. Then mu = c / (m g).
The two fits are alternated (c needs m only through the small m a_k correction).

The controller parameters are a dataclass. In simulation they are known; on a real robot
they can be identified from a free push without an object (``identify_free_push``, which
needs M, e.g. from the arm's Cartesian inertia, because a free push fixes only K/M), or from
training pushes of known mass and mu (``fit_controller``): K_p, K_d from the per-sample force
balance, then the effective M and t_c from the impulse balance over the transient. Effective
values also absorb what the 1-D model leaves out (joint-space dynamics, the normal force
exceeding m g).
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from phypush_data.errors import InputError
from phypush_model.config import GRAVITY_MPS2
from phypush_model.data import SAMPLE_PERIOD_S, WindowSet


@dataclass(frozen=True)
class ControllerParams:
    """Effective 1-D impedance controller of the pusher along the push axis, and the window
    layout the estimator reads it with."""

    m_eff_kg: float
    kp_npm: float  # N/m
    kd_nspm: float  # N s/m
    v_ref_mps: float | None = None  # None: each window's mean pre-contact velocity
    pre_contact: int = 3  # window index of the contact sample T_min
    rest_samples: int = 2  # window samples certainly before contact (v_ref; t0 = the last one)
    contact_time_samples: float = 2.5  # t_c: contact instant, in window samples
    transient_samples: int = 2  # samples after T_min in the mass fit
    steady_start: int = 30  # first sample of the steady (Coulomb) part
    fit_start: int = 3  # samples after T_min before the per-sample force balance is used (fit)
    dt_s: float = SAMPLE_PERIOD_S

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


def _cumtrapz(x: np.ndarray, dt_s: float) -> np.ndarray:
    """Running trapezoid integral along axis 1, starting at 0 on the first sample."""
    out = np.zeros_like(x)
    out[:, 1:] = np.cumsum(0.5 * (x[:, 1:] + x[:, :-1]), axis=1) * dt_s
    return out


def _deficits(v_mps: np.ndarray, p: ControllerParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(e, E1, E2), each (N, T), integrated from the last pre-contact sample."""
    v = np.asarray(v_mps, dtype=np.float64)
    k0 = max(p.rest_samples, 1) - 1
    if p.v_ref_mps is None:
        v_ref = v[:, : k0 + 1].mean(axis=1, keepdims=True)
    else:
        v_ref = np.full((v.shape[0], 1), p.v_ref_mps)
    e = v_ref - v
    e[:, : k0 + 1] = 0.0
    e1 = _cumtrapz(e, p.dt_s)
    return e, e1, _cumtrapz(e1, p.dt_s)


def contact_impulse(v_mps: np.ndarray, p: ControllerParams) -> np.ndarray:
    """J (N, T), N s: impulse the pusher delivered to the box since the last pre-contact sample."""
    e, e1, e2 = _deficits(v_mps, p)
    return p.kp_npm * e2 + p.kd_nspm * e1 + p.m_eff_kg * e


def contact_force(v_mps: np.ndarray, p: ControllerParams) -> tuple[np.ndarray, np.ndarray]:
    """(F, a), each (N, T): mean contact force (N) and EE acceleration (m/s^2) of each sample
    period ending at sample k (0 for k = 0)."""
    v = np.asarray(v_mps, dtype=np.float64)
    force = np.zeros_like(v)
    force[:, 1:] = np.diff(contact_impulse(v, p), axis=1) / p.dt_s
    acc = np.zeros_like(v)
    acc[:, 1:] = np.diff(v, axis=1) / p.dt_s
    return force, acc


def _transient(p: ControllerParams) -> slice:
    return slice(p.pre_contact + 1, p.pre_contact + 1 + p.transient_samples)


def _steady_friction(force: np.ndarray, acc: np.ndarray, mass_kg: np.ndarray | float,
                     p: ControllerParams) -> np.ndarray:
    s = slice(p.steady_start, None)
    return (force[:, s] - np.asarray(mass_kg).reshape(-1, 1) * acc[:, s]).mean(axis=1)


def _transient_mass(j: np.ndarray, v: np.ndarray, c_n: np.ndarray, p: ControllerParams) -> np.ndarray:
    s = _transient(p)
    t = (np.arange(v.shape[1])[s] - p.contact_time_samples) * p.dt_s  # time since contact
    momentum = j[:, s] - c_n[:, None] * t[None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.clip((momentum * v[:, s]).sum(axis=1) / (v[:, s] ** 2).sum(axis=1), 1e-2, None)


def friction_force(v_mps: np.ndarray, p: ControllerParams, mass_kg: np.ndarray | float = 0.0) -> np.ndarray:
    """c = mu m g (N) per window: mean of F - m a over the steady part (m a ~ 0 there)."""
    force, acc = contact_force(v_mps, p)
    return _steady_friction(force, acc, mass_kg, p)


def estimate_mass_mu(v_mps: np.ndarray, p: ControllerParams, *, iterations: int = 3,
                     gravity_mps2: float = GRAVITY_MPS2) -> tuple[np.ndarray, np.ndarray]:
    """(m, mu) per window: c from the steady part, m from the transient impulse balance.

    The two fits are alternated a few times so that a box still accelerating in the "steady"
    part (heavy objects recover slowly) does not bias c.
    """
    v = np.asarray(v_mps, dtype=np.float64)
    force, acc = contact_force(v, p)
    j = contact_impulse(v, p)
    mass_kg = np.zeros(v.shape[0])
    for _ in range(max(iterations, 1)):
        c_n = _steady_friction(force, acc, mass_kg, p)
        mass_kg = _transient_mass(j, v, c_n, p)
    with np.errstate(divide="ignore", invalid="ignore"):
        mu = np.clip(c_n / (mass_kg * gravity_mps2), 0.0, 2.0)
    return mass_kg, mu


def fit_controller(v_mps: np.ndarray, mass_kg: np.ndarray, mu: np.ndarray, *,
                   template: ControllerParams | None = None,
                   gravity_mps2: float = GRAVITY_MPS2) -> ControllerParams:
    """Effective controller parameters by least squares from windows of known m and mu.

    1. K_p, K_d (and a first M) from the per-sample force balance over the post-impact samples,
       K_p dE2/dt + K_d dE1/dt + M de/dt = m a + mu m g, jointly over every push.
    2. With K_p, K_d fixed: M and the contact instant t_c from the impulse balance over the
       transient, M e_k + c t_c = m v_k + c t_k - K_p E2_k - K_d E1_k, with c estimated from
       the steady part exactly as ``estimate_mass_mu`` does.
    ``template`` supplies the window layout (pre_contact, rest_samples, fit_start, ...).
    """
    base = template or ControllerParams(m_eff_kg=1.0, kp_npm=1.0, kd_nspm=1.0)
    v = np.asarray(v_mps, dtype=np.float64)
    mass_kg, mu = np.asarray(mass_kg, dtype=np.float64), np.asarray(mu, dtype=np.float64)
    keep = np.isfinite(mass_kg) & np.isfinite(mu) & np.isfinite(v).all(axis=1)
    if keep.sum() < 3:
        raise InputError("fit_controller needs at least 3 windows with known mass and mu")
    v, mass_kg, mu = v[keep], mass_kg[keep], mu[keep]
    e, e1, e2 = _deficits(v, base)
    first = base.pre_contact + base.fit_start
    per_bin = [np.diff(x, axis=1)[:, first - 1:] / base.dt_s for x in (e2, e1, e)]
    cols = np.stack([x.ravel() for x in per_bin], axis=1)  # columns for K_p, K_d, M
    acc = np.diff(v, axis=1)[:, first - 1:] / base.dt_s
    rhs = (mass_kg[:, None] * acc + (mu * mass_kg * gravity_mps2)[:, None]).ravel()
    (kp, kd, m_eff), *_ = np.linalg.lstsq(cols, rhs, rcond=None)
    p = dataclasses.replace(base, m_eff_kg=float(m_eff), kp_npm=float(kp), kd_nspm=float(kd))

    c_n = friction_force(v, p, mass_kg)  # the labels' m: the estimator converges to it
    s = _transient(p)
    t = np.arange(v.shape[1])[s] * p.dt_s
    k = t.size
    a2 = np.stack([e[:, s].ravel(), np.repeat(c_n, k)], axis=1)  # columns for M, t_c
    rhs2 = (mass_kg[:, None] * v[:, s] + c_n[:, None] * t[None, :]
            - p.kp_npm * e2[:, s] - p.kd_nspm * e1[:, s]).ravel()
    (m_eff, t_c), *_ = np.linalg.lstsq(a2, rhs2, rcond=None)
    return dataclasses.replace(p, m_eff_kg=float(m_eff), contact_time_samples=float(t_c / p.dt_s))


def identify_free_push(v_mps: np.ndarray, v_cmd_mps: float, m_eff_kg: float, *,
                       dt_s: float = SAMPLE_PERIOD_S) -> ControllerParams:
    """K_p, K_d from a free push (no object) that starts at rest, given the effective mass.

    Free motion from rest: M v(t) = K_p E2(t) - K_d x(t) with E2 the double integral of
    (v_cmd - v) and x the travelled distance, so a free push fixes K_p/M and K_d/M.
    """
    v = np.asarray(v_mps, dtype=np.float64).ravel()
    if v.size < 10 or not np.isfinite(v).all():
        raise InputError("a free push needs at least 10 finite velocity samples from rest")
    e1 = _cumtrapz((v_cmd_mps - v)[None, :], dt_s)[0]
    e2 = _cumtrapz(e1[None, :], dt_s)[0]
    x = _cumtrapz(v[None, :], dt_s)[0]
    (kp_over_m, kd_over_m), *_ = np.linalg.lstsq(np.stack([e2, -x], axis=1), v, rcond=None)
    return ControllerParams(m_eff_kg=m_eff_kg, kp_npm=float(kp_over_m * m_eff_kg),
                            kd_nspm=float(kd_over_m * m_eff_kg), dt_s=dt_s)


class AnalyticBaseline:
    """``fit`` identifies the controller from the training windows unless ``params`` is given."""

    name = "analytic"
    input_kind = "EE velocity (controller model, no learning)"

    def __init__(self, params: ControllerParams | None = None):
        self.params = params
        self.fixed = params is not None

    def fit(self, train: WindowSet) -> AnalyticBaseline:
        if not self.fixed:
            mass_kg, mu = train.labels()
            self.params = fit_controller(train.signal("velocity_mps"), mass_kg, mu)
        return self

    def predict(self, ws: WindowSet) -> tuple[np.ndarray, np.ndarray]:
        if self.params is None:
            raise RuntimeError("AnalyticBaseline.predict before fit (or give params)")
        return estimate_mass_mu(ws.signal("velocity_mps"), self.params)
