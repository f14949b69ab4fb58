"""Simulated pushes: (seed, push id) → labels → run → bin-averaged signals → failure flags.

A batch of pushes runs as one ``mujoco.batch.Batch`` (one simulation per push, stepped on a thread
pool; bit-identical at any thread count). Python runs only the 100 Hz controller, vectorised over
the batch, and the per-sample bookkeeping. Inside each 10 ms sample period the physics steps are
recorded and averaged (``signals.py``), because point samples alias the 1-3 ms impact impulse and
the free cube's contact chatter (facts §3).

The robot profile (``PushConfig.profile``) sets the scene's physics (scene.py) and three things of
this loop, each a no-op at its neutral value so the default profile reproduces the pushes of
before profiles bit for bit:
- ``command_latency_s``: the command computed at a sample instant is applied d = round(latency /
  timestep) physics steps later (a per-step control array; d may exceed one period);
- ``measurement_filter_s``: the joint speeds the robot reports are a first-order low-pass of the
  true ones, run at every physics step; the EE velocity is J(q)·(filtered q̇). The physics, the
  controller (which uses positions only) and the object's signals are unchanged;
- ``speed_scale``: the arm moves at scale × the commanded speed (steady start included), while the
  recorded command stays the nominal one, as a real robot's log shows what it was asked to do.

Domain randomization (``PushConfig.randomization``, ``robot/randomization.py``) draws per push:
``sample_push_params`` adds the push's ``Draw`` (from its own stream, so the labels are those of
a plain run), and ``randomize.py`` applies it inside the same batch. Without it nothing of that
path runs: plain pushes stay noise-free and bit-identical.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Sequence

import mujoco
import mujoco.batch
import numpy as np

from phypush_data.errors import InputError
from phypush_data.robot.profile import RobotProfile, default_profile
from phypush_data.robot.randomization import Draw, Randomization
from phypush_data.sim import randomize, signals
from phypush_data.robot.controller import CartesianGains, joint_velocity_command
from phypush_data.sim.scene import PUSH_DIRECTION, ContactMode, Scene, SceneKind, load_scene
from phypush_data.sim.signals import SimulatedPush

SAMPLE_PERIOD_S = 0.01  # 100 Hz, the real robot's logging and command rate
SAMPLE_PERIOD_NS = 10_000_000
PUSH_SPACING_S = 1.0  # idle time between successive pushes on a recording's clock
WINDOW_SAMPLES = 60
WINDOW_PRE_CONTACT = 3
# Samples a push must run past the nominal contact: the window (contact − 3 … contact + 57) plus
# room for the contact search (± 10) and a margin.
_SAMPLES_AFTER_CONTACT = WINDOW_SAMPLES - WINDOW_PRE_CONTACT + 13


@dataclass(frozen=True)
class PushConfig:
    """Everything that decides a simulated push except its (seed, push id).

    ``duration_s`` is resolved when the config is built (None: auto, from the profile's actual
    speed). ``dataclasses.replace`` keeps the resolved value, so pass ``duration_s=None`` along
    when replacing the profile or the speed."""

    scene: SceneKind = SceneKind.PANDA
    contact: ContactMode = ContactMode.CONTACT
    speed_mps: float = 0.08
    # None: just long enough for the window after the nominal contact plus margin (1.08 s at
    # 0.08 m/s: contact at 0.375 s, sample 38; the window ends at sample 95)
    duration_s: float | None = None
    mass_range_kg: tuple[float, float] = (0.2, 3.0)
    mu_range: tuple[float, float] = (0.15, 0.7)
    # Shift the cube along the push axis by U[0, speed · 10 ms) so the contact falls at a random
    # phase of the 100 Hz sampling clock, as on the real robot.
    phase_jitter: bool = True
    pusher_mu: float | None = None  # None: the pad friction of the MJCF (0.15)
    gains: CartesianGains = field(default_factory=CartesianGains)
    tip_angle_deg: float = 10.0  # cube tilt that counts as tipping over
    # The robot's physics (phypush_data.robot); serialised by value, so a recording carries it.
    profile: RobotProfile = field(default_factory=default_profile)
    # Per-push domain randomization around the profile; None: every push at the profile, no noise.
    randomization: Randomization | None = None

    def __post_init__(self) -> None:
        for name in ("mass_range_kg", "mu_range"):
            lo, hi = getattr(self, name)
            if not (0 < lo <= hi) or not np.isfinite(hi):
                raise InputError(f"{name} must be two positive numbers A <= B, got {lo} {hi}")
            object.__setattr__(self, name, (float(lo), float(hi)))
        if not 0 < self.speed_mps <= 0.5:
            raise InputError(f"speed must be in (0, 0.5] m/s, got {self.speed_mps}")
        if not isinstance(self.profile, RobotProfile):
            raise InputError(f"profile must be a RobotProfile, got {type(self.profile).__name__}")
        if self.randomization is not None:
            if not isinstance(self.randomization, Randomization):
                raise InputError(f"randomization must be a Randomization, got {type(self.randomization).__name__}")
            scene = load_scene(self.scene, self.contact, self.profile)
            self.randomization.check(self.profile, cube_edge_m=scene.cube_edges_m[0],
                                     has_arm=self.scene is SceneKind.PANDA)
        if self.duration_s is None:
            scene = load_scene(self.scene, self.contact, self.profile)
            needed = _samples_needed(scene, self.slowest_speed_mps, self.extra_contact_delay_s(scene))
            object.__setattr__(self, "duration_s", round(needed * SAMPLE_PERIOD_S, 6))
        if self.duration_s <= 0:
            raise InputError(f"duration must be positive, got {self.duration_s} s")
        if self.pusher_mu is not None and self.pusher_mu < 0:
            raise InputError(f"pusher friction must be >= 0, got {self.pusher_mu}")

    @property
    def actual_speed_mps(self) -> float:
        """The speed the arm really moves at: commanded × the profile's speed_scale."""
        return self.speed_mps * self.profile.get("speed_scale")

    @property
    def slowest_speed_mps(self) -> float:
        """The slowest speed a push of this config moves at (the randomized speed_scale's low end)."""
        if self.randomization is None:
            return self.actual_speed_mps
        return self.speed_mps * self.randomization.bounds("speed_scale", self.profile.get("speed_scale"))[0]

    def extra_contact_delay_s(self, scene: Scene) -> float:
        """How much later than the scene's cube the smallest randomized cube is touched (its near
        face is farther: the centre stays), at the slowest speed."""
        if self.randomization is None:
            return 0.0
        h0 = float(scene.cube_half_size_m[0])
        h_min = self.randomization.bounds("cube_edge_m", 2 * h0)[0] / 2
        return max(0.0, h0 - h_min) / self.slowest_speed_mps

    @property
    def n_samples(self) -> int:
        return int(round(self.duration_s / SAMPLE_PERIOD_S))

    @property
    def push_spacing_ns(self) -> int:
        return int(round((self.n_samples * SAMPLE_PERIOD_S + PUSH_SPACING_S) * 1e9))

    def to_dict(self) -> dict:
        d = asdict(self)
        d.update(scene=self.scene.value, contact=self.contact.value,
                 mass_range_kg=list(self.mass_range_kg), mu_range=list(self.mu_range),
                 gains=self.gains.to_dict(), profile=self.profile.to_dict())
        if self.randomization is None:
            d.pop("randomization")  # a plain config's dict (and so its shards) stays as before
        else:
            d["randomization"] = self.randomization.to_dict()
        return d

    @classmethod
    def from_dict(cls, d: dict) -> PushConfig:
        d = dict(d)
        d["scene"], d["contact"] = SceneKind(d["scene"]), ContactMode(d["contact"])
        d["mass_range_kg"], d["mu_range"] = tuple(d["mass_range_kg"]), tuple(d["mu_range"])
        d["gains"] = CartesianGains(**d["gains"])
        # a config written before profiles existed has none: it was simulated at the MJCF's values,
        # which the shipped default reproduces until a calibration replaces it
        d["profile"] = RobotProfile.from_dict(d["profile"]) if "profile" in d else default_profile()
        if d.get("randomization") is not None:
            d["randomization"] = Randomization.from_dict(d["randomization"])
        return cls(**d)


@dataclass(frozen=True)
class PushParams:
    """What varies between pushes: a pure function of (seed, push id) via ``sample_push_params``."""

    push_id: int
    mass_kg: float
    mu: float
    cube_offset_m: float = 0.0  # along the push axis
    randomized: Draw | None = None  # domain randomization: what this push drew; None: the profile


def sample_push_params(config: PushConfig, seed: int, push_id: int) -> PushParams:
    """Labels of push ``push_id``: a fresh generator from SeedSequence([seed, push_id]). With
    ``config.randomization``, its draw comes from separate streams (robot/randomization.py), so
    the labels do not change."""
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), int(push_id)]))
    mass = float(rng.uniform(*config.mass_range_kg))
    mu = float(rng.uniform(*config.mu_range))
    offset = float(rng.uniform(0.0, config.speed_mps * SAMPLE_PERIOD_S)) if config.phase_jitter else 0.0
    draw = None
    if config.randomization is not None:
        edge = load_scene(config.scene, config.contact, config.profile).cube_edges_m[0]
        draw = config.randomization.draw(config.profile, seed, push_id, cube_edge_m=edge)
    return PushParams(push_id=int(push_id), mass_kg=mass, mu=mu, cube_offset_m=offset, randomized=draw)


def nominal_contact_s(scene: Scene, speed_mps: float) -> float:
    """Time from the push start until the pad reaches the cube face at ``speed_mps``."""
    axis = int(np.argmax(np.abs(PUSH_DIRECTION)))
    pad_half_m = float(scene.model.geom_size[scene.pusher_geom][1])
    gap_m = (scene.cube_start_m[axis] - scene.cube_half_size_m[axis]) - (scene.ee_start_m[axis] + pad_half_m)
    return gap_m / speed_mps


def _samples_needed(scene: Scene, speed_mps: float, extra_s: float = 0.0) -> int:
    contact_s = nominal_contact_s(scene, speed_mps)
    if extra_s:  # only a randomized config adds a term: a plain one keeps today's arithmetic
        contact_s += extra_s
    return int(np.ceil(contact_s / SAMPLE_PERIOD_S - 1e-9)) + _SAMPLES_AFTER_CONTACT


def auto_duration_s(scene: Scene, speed_mps: float) -> float:
    """The shortest push that fits the window after the nominal contact, plus margin."""
    return round(_samples_needed(scene, speed_mps) * SAMPLE_PERIOD_S, 6)


def check_duration(scene: Scene, config: PushConfig) -> None:
    needed = _samples_needed(scene, config.slowest_speed_mps, config.extra_contact_delay_s(scene))
    if config.n_samples < needed:
        raise InputError(
            f"a {config.duration_s} s push at {config.speed_mps} m/s ends before the 60-sample "
            f"window after contact", hint=f"use a duration of at least {needed * SAMPLE_PERIOD_S:.2f} s")


@dataclass
class _Rollout:
    """Raw per-sample arrays of a batch; sample j closes sample period j (bin j)."""

    q: np.ndarray  # (n, S, J) robot joints at sample instants
    qd: np.ndarray
    ee_p: np.ndarray  # (n, S, 3)
    ee_rot: np.ndarray  # (n, S, 3, 3)
    ee_twist: np.ndarray  # (n, S, 6) measured J·q̇
    cmd_twist: np.ndarray  # (n, S, 6) sent at the sample instant
    cube_qpos: np.ndarray  # (n, S + 1, nq_cube) at instants 0 … S
    cube_qvel: np.ndarray  # (n, S + 1, nv_cube)
    push_force: np.ndarray  # (n, S, 3) period means, on the cube
    table_force: np.ndarray  # (n, S, 3) period means (contact mode), on the cube
    cube_qfrc: np.ndarray  # (n, S, 3) period means of the cube dofs' constraint force (planar)
    touched: np.ndarray  # (n, S) bool: pusher-cube contact in any step of the period
    unstable: np.ndarray  # (n,) bool


def _measure_ee(scene: Scene, q: np.ndarray, qd: np.ndarray):
    if scene.kinematics is not None:
        p, rot, jac = scene.kinematics.pose_and_jacobian(q)
        return p, rot, jac, (jac @ qd[..., None])[..., 0]
    p = scene.pusher_start_m + q[:, :1] * PUSH_DIRECTION
    rot = np.broadcast_to(np.eye(3), (len(q), 3, 3))
    twist = np.concatenate([qd[:, :1] * PUSH_DIRECTION, np.zeros((len(q), 3))], axis=1)
    return p, rot, None, twist


def _filter_gain(tau_s: float, timestep_s: float) -> float | None:
    """Per-physics-step gain α of the first-order low-pass y += α (x − y) (exact for a signal held
    over the step: α = 1 − exp(−h/τ)); None for no filter."""
    return None if tau_s <= 0 else float(-np.expm1(-timestep_s / tau_s))


def _batch_draws(scene: Scene, config: PushConfig, params: Sequence[PushParams]) -> randomize.BatchDraws | None:
    if all(p.randomized is None for p in params):
        return None
    return randomize.batch_draws(scene, config.profile, [p.randomized for p in params])


def _run(scene: Scene, config: PushConfig, params: Sequence[PushParams], nthread: int,
         bd: randomize.BatchDraws | None = None) -> _Rollout:
    n, n_samples = len(params), config.n_samples
    substeps = int(round(SAMPLE_PERIOD_S / scene.timestep_s))
    model = scene.model
    batch = scene.new_batch(n, nthread)
    mass_kg = np.array([p.mass_kg for p in params])
    scene.apply_labels(batch, mass_kg, np.array([p.mu for p in params]), config.pusher_mu)
    v_nominal, v_actual = config.speed_mps, config.actual_speed_mps
    if bd is not None:
        randomize.apply_model(scene, batch, bd, mass_kg)
    scene.set_initial_state(batch, v_actual, np.array([p.cube_offset_m for p in params]),
                            config.gains.damping_m)
    v_push = np.full(n, v_actual) if bd is None else v_nominal * bd.speed_scale
    if bd is not None:
        randomize.set_start_state(scene, batch, bd, v_push, config.gains.damping_m)
    qpos, qvel, ctrl = batch.bind("qpos"), batch.bind("qvel"), batch.bind("ctrl")
    nq_cube = 7 if scene.mode is ContactMode.CONTACT else 3
    nv_cube = 6 if scene.mode is ContactMode.CONTACT else 3
    cq, cd = scene.cube_qpos, scene.cube_dof
    record = ("sensordata", "qfrc_constraint") if scene.mode is ContactMode.PLANAR else ("sensordata",)
    out = {"sensordata": np.empty((n, substeps, model.nsensordata))}
    if scene.mode is ContactMode.PLANAR:
        out["qfrc_constraint"] = np.empty((n, substeps, model.nv))
    # latency: the command of sample k acts from physics step k·substeps + delay on; with
    # delay = periods·substeps + split, period k runs `split` steps on command k − periods − 1,
    # then the rest on command k − periods (the commands before the first are the first: the arm
    # starts in steady motion under it)
    delay_periods, delay_split = divmod(int(round(config.profile.get("command_latency_s") / scene.timestep_s)),
                                        substeps)
    delayed = delay_periods > 0 or delay_split > 0
    sent: list[np.ndarray] = []
    control = np.empty((n, substeps, model.nu)) if delayed else None
    alpha = _filter_gain(config.profile.get("measurement_filter_s"), scene.timestep_s)
    if bd is not None:  # per-simulation latency and filter
        delayed = bool((bd.delay_steps > 0).any())
        sent_all = np.empty((n_samples, n, model.nu))
        alpha = bd.filter_alpha if bd.any_filter else None
    if alpha is not None:
        record += ("qvel",)
        out["qvel"] = np.empty((n, substeps, model.nv))
        qd_reported = scene.joint_velocities(qvel)  # steady start: the filter is settled
    J = scene.n_robot_joints
    r = _Rollout(
        q=np.empty((n, n_samples, J)), qd=np.empty((n, n_samples, J)), ee_p=np.empty((n, n_samples, 3)),
        ee_rot=np.empty((n, n_samples, 3, 3)), ee_twist=np.empty((n, n_samples, 6)),
        cmd_twist=np.empty((n, n_samples, 6)), cube_qpos=np.empty((n, n_samples + 1, nq_cube)),
        cube_qvel=np.empty((n, n_samples + 1, nv_cube)), push_force=np.zeros((n, n_samples, 3)),
        table_force=np.zeros((n, n_samples, 3)), cube_qfrc=np.zeros((n, n_samples, 3)),
        touched=np.zeros((n, n_samples), bool), unstable=np.zeros(n, bool))
    # the command recorded is the nominal one; only the motion carries the speed error
    axis6 = np.concatenate([PUSH_DIRECTION, np.zeros(3)])
    cmd_offset = (v_nominal - v_actual) * axis6 if bd is None else (v_nominal - v_push)[:, None] * axis6
    offset_cmd = v_actual != v_nominal or bd is not None
    pusher, table = scene.pusher_on_cube, scene.table_on_cube
    for k in range(n_samples + 1):
        q = scene.joint_positions(qpos)
        qd = scene.joint_velocities(qvel) if alpha is None else qd_reported.copy()
        r.cube_qpos[:, k], r.cube_qvel[:, k] = qpos[:, cq:cq + nq_cube], qvel[:, cd:cd + nv_cube]
        p, rot, jac, twist = _measure_ee(scene, q, qd)
        if jac is not None:
            cmd, cmd_twist = joint_velocity_command(jac, p, rot, scene.ee_start_m, scene.ee_start_rot,
                                                    v_push, PUSH_DIRECTION, config.gains)
        else:  # slider: the servo's set-point is the push speed
            cmd = v_push[:, None]
            cmd_twist = np.concatenate([v_push[:, None] * PUSH_DIRECTION, np.zeros((n, 3))], axis=1)
        if offset_cmd:
            cmd_twist = cmd_twist + cmd_offset
        if k > 0:  # sample k−1 closes period k−1
            j = k - 1
            r.q[:, j], r.qd[:, j], r.ee_p[:, j], r.ee_rot[:, j] = q, qd, p, rot
            r.ee_twist[:, j], r.cmd_twist[:, j] = twist, cmd_twist
        if k == n_samples:
            break
        # a diverged simulation must not poison the others' numpy: give it a harmless command
        finite = np.isfinite(cmd).all(axis=1)
        r.unstable |= ~finite
        warnings_before = batch.warning[:, :, 1].sum(axis=1)
        try:
            if not delayed:
                ctrl[:] = np.where(finite[:, None], cmd, 0.0)
                batch.rollout(substeps, record=record, out=out)
            elif bd is not None:
                sent_all[k] = np.where(finite[:, None], cmd, 0.0)
                batch.rollout(substeps, control=randomize.delayed_control(sent_all, k, bd.delay_steps, substeps),
                              control_spec=int(mujoco.mjtState.mjSTATE_CTRL), record=record, out=out)
            else:
                sent.append(np.where(finite[:, None], cmd, 0.0))
                control[:, :delay_split] = sent[max(0, k - delay_periods - 1)][:, None]
                control[:, delay_split:] = sent[max(0, k - delay_periods)][:, None]
                batch.rollout(substeps, control=control, control_spec=int(mujoco.mjtState.mjSTATE_CTRL),
                              record=record, out=out)
        except mujoco.batch.SimulationError as exc:
            r.unstable[exc.ids] = True
        r.unstable |= batch.warning[:, :, 1].sum(axis=1) > warnings_before
        if alpha is not None and bd is None:
            for step_qvel in np.moveaxis(scene.joint_velocities(out["qvel"]), 1, 0):
                qd_reported += alpha * (step_qvel - qd_reported)
        elif alpha is not None:  # per simulation; unfiltered ones report the true speed
            filtered = np.isfinite(alpha)[:, None]
            gain = np.where(filtered, alpha[:, None], 0.0)
            for step_qvel in np.moveaxis(scene.joint_velocities(out["qvel"]), 1, 0):
                qd_reported = np.where(filtered, qd_reported + gain * (step_qvel - qd_reported), step_qvel)
        sensors = out["sensordata"]
        r.touched[:, k] = (sensors[:, :, pusher.found] > 0).any(axis=1)
        r.push_force[:, k] = sensors[:, :, pusher.force].mean(axis=1)
        if table is not None:
            r.table_force[:, k] = sensors[:, :, table.force].mean(axis=1)
        else:
            r.cube_qfrc[:, k] = out["qfrc_constraint"][:, :, cd:cd + 3].mean(axis=1)
    return r


def simulate_pushes(config: PushConfig, params: Sequence[PushParams], *, seed: int | None = None,
                    nthread: int = 0) -> list[SimulatedPush]:
    """Run pushes as one batch on ``nthread`` threads (0: all cores); results do not depend on
    ``nthread`` or on which pushes share the batch."""
    if not params:
        return []
    scene = load_scene(config.scene, config.contact, config.profile)
    check_duration(scene, config)
    bd = _batch_draws(scene, config, params)
    rollout = _run(scene, config, params, nthread, bd)
    if bd is not None:  # what the robot reports: noise on the measured EE velocity only
        randomize.add_sensor_noise(rollout.ee_twist, bd)
    return [signals.build_push(scene, config, p, rollout, i, seed=seed,
                               sample_period_s=SAMPLE_PERIOD_S, sample_period_ns=SAMPLE_PERIOD_NS,
                               window=(WINDOW_PRE_CONTACT, WINDOW_SAMPLES))
            for i, p in enumerate(params)]


def simulate_push(seed: int, push_id: int, config: PushConfig | None = None) -> SimulatedPush:
    """Regenerate one push exactly as ``phypush-data record sim --seed seed`` wrote it."""
    config = config or PushConfig()
    return simulate_pushes(config, [sample_push_params(config, seed, push_id)], seed=seed, nthread=1)[0]

