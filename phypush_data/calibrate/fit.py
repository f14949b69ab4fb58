"""Fit a robot profile to real conditions: search chosen parameters for the smallest trace error.

The cost is the sum over conditions of the squared mean-trace RMSE over the model window
(``report.rms_mps``): every condition counts the same, whatever its push count. The search is
derivative-free Nelder–Mead (default; restarted from its best point with a fresh simplex while
that still gains) or ``least_squares`` on the stacked residuals (it tends to stop in a local
minimum here), both bounded by the parameters' specs and a hard evaluation budget, both
deterministic: the simulator is, and so are the starts.

Parameters are named as in the profile (``robot.profile.PARAMETERS``):
- ``name`` of a scalar: that value (``speed_scale``);
- ``name[i]``: one entry of a per-joint vector (``joint_frictionloss_nm[2]``: joint 3);
- ``name`` of a vector: one factor scaling the whole vector (``impedance_kp_nm_per_rad``), so the
  per-joint ratios stay as they are and the search has one dimension per physical effect.

The search runs in coordinates where one unit is a natural step of each parameter, so one
tolerance fits all: a factor e^0.3 for a positive parameter whose range spans several times its
start (inertia, gains, friction: a fit may have to move them by factors), else 20 % of the start
value, at most a tenth of the range (speed_scale: 0.04).
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from phypush_data.errors import InputError
from phypush_data.robot.profile import PARAMETERS

# Where the first experiment (sim-real-gap.md) found the levers: joint-3 dry friction, the
# impedance gains, the arm's inertia and the commanded-speed error. Added one at a time to these
# five on the five real calibration conditions (150-300 more evaluations each), joint damping,
# command latency, a measured-velocity filter, pad compliance and the cube's distance from the
# base each lowered the summed squared RMSE by at most 0.7 of 8.5 (mm/s)² (the distance mostly by
# trading against the inertia and gains), so they stay out of the default; `--params` adds them.
DEFAULT_PARAMS = ("joint_frictionloss_nm[2]", "impedance_kp_nm_per_rad", "impedance_kd_nms_per_rad",
                  "joint_armature_kgm2", "speed_scale")
_SPEC = re.compile(r"^(?P<name>[a-z0-9_]+)(?:\[(?P<index>\d+)\])?$")
STEP_FRACTION = 0.2
STEP_RANGE_FRACTION = 0.1
LOG_RANGE_FACTOR = 3.0
LOG_STEP = 0.3  # one unit = a factor of e^0.3 ≈ 1.35
LOG_FLOOR = 1e-3  # log coordinates reach down to this fraction of the start value (≈ 0 in effect)
FAILED_COST_MM2 = 1e4  # a condition that cannot be simulated costs as much as a 100 mm/s RMSE
MAX_RESTARTS = 3
RESTART_GAIN_MM2 = 0.05  # a Nelder–Mead run that gains less than this ends the search


class _BudgetSpent(Exception):
    """Internal: the evaluation budget is spent; the best point so far is the result."""


def _bounds_of(spec, index: int | None) -> tuple[np.ndarray, np.ndarray]:
    lo = np.broadcast_to(np.asarray(spec.lo, dtype=np.float64), (spec.size,))
    hi = np.broadcast_to(np.asarray(spec.hi, dtype=np.float64), (spec.size,))
    return (lo, hi) if index is None else (lo[index:index + 1], hi[index:index + 1])


@dataclass(frozen=True)
class FitParameter:
    text: str  # as given
    name: str
    index: int | None  # an entry of a vector
    scale: bool  # one factor on a whole vector
    start: tuple[float, ...]  # the start profile's value(s)
    lo: float  # bounds of the searched number (value, or factor)
    hi: float

    @property
    def x0(self) -> float:
        return 1.0 if self.scale else self.start[0]

    @property
    def log_scale(self) -> bool:
        """Searched in log coordinates: a positive value whose range spans several times it (inertia,
        gains, friction), where a fit may need to move by factors rather than by steps."""
        return self.x0 > 0 and self.hi >= LOG_RANGE_FACTOR * self.x0

    @property
    def step(self) -> float:
        """One search unit: a factor exp(LOG_STEP) in log coordinates, else this much of the value."""
        if self.log_scale:
            return LOG_STEP
        base = STEP_FRACTION * abs(self.x0) if self.x0 != 0 else STEP_FRACTION
        span = self.hi - self.lo
        return min(base, STEP_RANGE_FRACTION * span) if np.isfinite(span) and span > 0 else base

    def to_x(self, u: float) -> float:
        """Search coordinate → value (or factor), inside the bounds."""
        x = self.x0 * float(np.exp(u * self.step)) if self.log_scale else self.x0 + u * self.step
        return float(min(max(x, self.lo), self.hi))

    def u_bounds(self) -> tuple[float, float]:
        if self.log_scale:
            floor = max(self.lo, LOG_FLOOR * self.x0)
            return float(np.log(floor / self.x0) / self.step), float(np.log(self.hi / self.x0) / self.step)
        return (self.lo - self.x0) / self.step, (self.hi - self.x0) / self.step

    def apply(self, profile, x: float):
        if self.scale:  # clipped: a factor at its bound may overshoot an entry's range by a rounding
            spec = PARAMETERS[self.name]
            return profile.replace(**{self.name: tuple(float(np.clip(v * x, spec.lo, spec.hi)) for v in self.start)})
        if self.index is None:
            return profile.replace(**{self.name: float(x)})
        values = list(profile.get(self.name))
        values[self.index] = float(x)
        return profile.replace(**{self.name: tuple(values)})

    def value(self, x: float) -> float | list[float]:
        """What the profile holds for search value ``x`` (the scaled vector for a factor)."""
        return [float(v) * x for v in self.start] if self.scale else float(x)


def parse_parameters(texts: Sequence[str], profile) -> list[FitParameter]:
    """``--params`` entries → FitParameter (one line per mistake: unknown, out of range, ...)."""
    registry = PARAMETERS
    out: list[FitParameter] = []
    for text in texts:
        m = _SPEC.match(text.strip())
        if m is None or m["name"] not in registry:
            raise InputError(f"unknown profile parameter {text!r}",
                             hint="one of " + ", ".join(sorted(registry)) + "; a vector entry as name[i]")
        name, spec = m["name"], registry[m["name"]]
        value = profile.get(name)
        vector = spec.size > 1
        if m["index"] is not None:
            index = int(m["index"])
            if not vector or index >= spec.size:
                raise InputError(f"{text}: {name} has {spec.size} value(s); index 0..{spec.size - 1}")
            lo, hi = _bounds_of(spec, index)
            out.append(FitParameter(text, name, index, False, (float(value[index]),), float(lo[0]), float(hi[0])))
        elif vector:
            start = np.asarray(value, dtype=np.float64)
            if not np.any(start != 0):
                raise InputError(f"{text}: every entry is 0, so it cannot be scaled; fit entries as {name}[i]")
            lo, hi = _bounds_of(spec, None)
            nz = start != 0
            with np.errstate(divide="ignore"):
                f_lo = np.where(start[nz] > 0, lo[nz] / start[nz], hi[nz] / start[nz])
                f_hi = np.where(start[nz] > 0, hi[nz] / start[nz], lo[nz] / start[nz])
            out.append(FitParameter(text, name, None, True, tuple(float(v) for v in start),
                                    float(max(0.0, np.max(f_lo))), float(np.min(f_hi))))
        else:
            lo, hi = _bounds_of(spec, None)
            out.append(FitParameter(text, name, None, False, (float(value),), float(lo[0]), float(hi[0])))
    keys = [(p.name, p.index) for p in out]
    if len(set(keys)) != len(keys) or any((p.name, None) in keys and p.index is not None for p in out):
        raise InputError("--params names a parameter twice (or a vector and one of its entries)")
    if not out:
        raise InputError("--params is empty")
    return out


def apply_all(profile, params: Sequence[FitParameter], x: np.ndarray):
    for p, xi in zip(params, x):
        profile = p.apply(profile, float(xi))
    return profile


@dataclass(frozen=True)
class FitResult:
    profile: object  # the fitted RobotProfile
    params: tuple[FitParameter, ...]
    x: tuple[float, ...]
    cost_mm2: float  # Σ RMSE² over the conditions at the optimum, (mm/s)²
    start_cost_mm2: float
    evaluations: int
    method: str
    message: str

    def values(self) -> dict[str, float | list[float]]:
        return {p.text: p.value(x) for p, x in zip(self.params, self.x)}


ResidualFn = Callable[[object], list[np.ndarray | None]]  # profile → per-condition (sim − real) windows


def fit_profile(profile, params: Sequence[FitParameter], residuals: ResidualFn, *, method: str = "nelder-mead",
                max_evals: int = 200, on_eval: Callable[[int, float], None] | None = None) -> FitResult:
    """Minimise Σ_c mean(residual_c²) over ``params`` from ``profile``'s values.

    ``residuals(profile)`` returns one array per condition (None: it failed to simulate)."""
    from scipy import optimize

    x0 = np.array([p.x0 for p in params])
    u_lo, u_hi = (np.array(b) for b in zip(*(p.u_bounds() for p in params)))

    def to_x(u: np.ndarray) -> np.ndarray:
        return np.array([p.to_x(float(ui)) for p, ui in zip(params, u)])

    evals = [0]
    best: list = [np.inf, x0, np.zeros(len(params))]  # cost, values, search coordinates

    seen: dict[tuple, np.ndarray] = {}  # Nelder–Mead's first simplex vertex is the start again

    def stacked(u: np.ndarray) -> np.ndarray:
        u = np.asarray(u, dtype=np.float64)
        key = tuple(u.tolist())
        if key in seen:
            return seen[key]
        if evals[0] >= max_evals:
            raise _BudgetSpent  # a hard cap: least_squares does not count its Jacobian's evaluations
        x = to_x(u)
        parts = []
        for r in residuals(apply_all(profile, params, x)):
            if r is None or not len(r):
                parts.append(np.full(1, np.sqrt(FAILED_COST_MM2)))
            else:  # mm/s, scaled so that Σ squares = Σ_c RMSE_c²
                parts.append(1e3 * np.asarray(r) / np.sqrt(len(r)))
        res = np.concatenate(parts)
        cost = float(res @ res)
        evals[0] += 1
        if cost < best[0]:
            best[:] = [cost, x, u.copy()]
        if on_eval is not None:
            on_eval(evals[0], best[0])
        seen[key] = res
        return res

    start_cost = float(np.sum(stacked(np.zeros(len(params))) ** 2))
    message = ""
    if method == "nelder-mead":
        # Restart from the best point with a fresh simplex while the budget lasts: a simplex that
        # collapsed along one direction early stays blind to it (a standard remedy), and a restart
        # that finds nothing better ends the search.
        u = np.zeros(len(params))
        message, previous = "", start_cost
        for _ in range(MAX_RESTARTS + 1):
            budget = max_evals - evals[0]
            if budget < 1:
                break
            simplex = np.clip(u + np.vstack([np.zeros(len(params)), np.eye(len(params))]), u_lo, u_hi)
            try:
                result = optimize.minimize(lambda v: float(np.sum(stacked(v) ** 2)), u, method="Nelder-Mead",
                                           bounds=list(zip(u_lo, u_hi)),
                                           options={"maxfev": budget, "initial_simplex": simplex,
                                                    "xatol": 1e-2, "fatol": 1e-3})
            except _BudgetSpent:
                message = "evaluation budget spent"
                break
            message = str(result.message)
            u = best[2].copy()
            if not result.success or previous - best[0] < RESTART_GAIN_MM2:
                break
            previous = best[0]
    elif method == "least-squares":
        try:
            result = optimize.least_squares(stacked, np.zeros(len(params)), bounds=(u_lo, u_hi), method="trf",
                                            diff_step=0.05, x_scale=1.0, xtol=1e-4, ftol=1e-6)
            message = str(result.message)
        except _BudgetSpent:
            message = "evaluation budget spent"
    else:
        raise InputError(f"unknown fit method {method!r}; use nelder-mead or least-squares")
    x = best[1]  # the best profile any evaluation saw (the optimisers report their own last point)
    return FitResult(apply_all(profile, params, x), tuple(params), tuple(float(v) for v in x), float(best[0]),
                     start_cost, evals[0], method, message)
