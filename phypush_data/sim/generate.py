"""Generate a simulated dataset: shards of pushes on all cores, resumable, with the config stored.

Layout of the output folder::

    DIR/sim_config.json      what made the data (checked again on every rerun)
    DIR/shard-00000.mcap     pushes 0 … shard_size − 1
    DIR/shard-00001.mcap     …

Shard k always holds push ids [k·S, (k+1)·S), every push a pure function of (seed, push id), and
a shard is written to a temporary name and renamed when complete. So a rerun after an interruption
simulates only the missing shards and the folder ends byte-identical to an uninterrupted run, with
any number of workers.
"""
from __future__ import annotations

import json
import os
import time
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Callable, Iterable

import mujoco
import numpy as np

from phypush_data.errors import InputError, RecordingError
from phypush_data.recording import Recorder, iter_pushes
from phypush_data.records import PushStatus, SessionInfo, Source
from phypush_data.sim.push import PushConfig, SimulatedPush, sample_push_params, simulate_pushes
from phypush_data.sim.scene import SceneKind

CONFIG_NAME = "sim_config.json"
CONFIG_FORMAT = "phypush-sim-config/1"
DEFAULT_SHARD_SIZE = 256

ProgressCallback = Callable[[int, int], None]  # (pushes done, pushes in total)


@dataclass(frozen=True)
class GenerateConfig:
    push: PushConfig = field(default_factory=PushConfig)
    n_pushes: int = 1000
    seed: int = 0
    shard_size: int = DEFAULT_SHARD_SIZE

    def __post_init__(self) -> None:
        if self.n_pushes < 1:
            raise InputError(f"the number of pushes must be >= 1, got {self.n_pushes}")
        if self.shard_size < 1:
            raise InputError(f"the shard size must be >= 1, got {self.shard_size}")
        if self.seed < 0:
            raise InputError(f"the seed must be >= 0, got {self.seed}")

    @property
    def n_shards(self) -> int:
        return -(-self.n_pushes // self.shard_size)

    def shard_push_ids(self, shard: int) -> range:
        return range(shard * self.shard_size, min((shard + 1) * self.shard_size, self.n_pushes))

    def to_dict(self) -> dict:
        return {"n_pushes": self.n_pushes, "seed": self.seed, "shard_size": self.shard_size,
                "push": self.push.to_dict()}

    @classmethod
    def from_dict(cls, d: dict) -> GenerateConfig:
        return cls(push=PushConfig.from_dict(d["push"]), n_pushes=int(d["n_pushes"]), seed=int(d["seed"]),
                   shard_size=int(d["shard_size"]))


@dataclass(frozen=True)
class GenerateSummary:
    out_dir: Path
    n_pushes: int
    n_ok: int
    failures: dict[str, int]  # reason → count
    shards_written: int
    shards_resumed: int
    n_simulated: int  # pushes simulated by this run (the others were resumed)
    seconds: float
    workers: int

    @property
    def n_failed(self) -> int:
        return sum(self.failures.values())

    def to_dict(self) -> dict:
        return {"out_dir": str(self.out_dir), "n_pushes": self.n_pushes, "n_ok": self.n_ok,
                "n_failed": self.n_failed, "failures": dict(self.failures),
                "shards_written": self.shards_written, "shards_resumed": self.shards_resumed,
                "n_simulated": self.n_simulated, "seconds": self.seconds, "workers": self.workers,
                "pushes_per_s": self.n_simulated / self.seconds if self.seconds > 0 else 0.0}


def available_cores() -> int:
    """Cores this process may run on (the affinity mask, where the OS has one)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def shard_path(out_dir: Path, shard: int) -> Path:
    return Path(out_dir) / f"shard-{shard:05d}.mcap"


def _provenance() -> dict[str, str]:
    try:
        phypush = version("phypush")
    except PackageNotFoundError:  # running from a source tree that is not installed
        phypush = "unknown"
    return {"mujoco": mujoco.__version__, "numpy": np.__version__, "phypush": phypush}


def _config_document(config: GenerateConfig) -> dict:
    return {"format": CONFIG_FORMAT, "generation": config.to_dict(), "provenance": _provenance()}


def _check_or_write_config(out_dir: Path, config: GenerateConfig) -> bool:
    """True when resuming an earlier run of the same config; raises when it differs."""
    path = out_dir / CONFIG_NAME
    wanted = _config_document(config)
    if path.exists():
        try:
            stored = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise InputError(f"cannot read the stored generation config: {exc}", path=path) from exc
        for section, what in (("format", "file format"), ("generation", "configuration"),
                              ("provenance", "software version")):
            if stored.get(section) != wanted[section]:
                diff = _first_difference(stored.get(section), wanted[section])
                raise InputError(f"this folder was generated with a different {what} ({diff})", path=path,
                                 hint="rerun with the original options, or write to a new --out folder")
        return True
    if any(out_dir.glob("shard-*.mcap")):
        raise InputError(f"shards but no {CONFIG_NAME}: not a folder this tool wrote", path=out_dir,
                         hint="write to a new --out folder")
    out_dir.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(wanted, indent=2, sort_keys=True) + "\n")
    os.replace(tmp, path)
    return False


def _first_difference(stored, wanted, prefix: str = "") -> str:
    if isinstance(stored, dict) and isinstance(wanted, dict):
        for key in sorted(set(stored) | set(wanted)):
            if stored.get(key) != wanted.get(key):
                return _first_difference(stored.get(key), wanted.get(key), f"{prefix}{key}.")
    return f"{prefix.rstrip('.') or 'value'}: stored {stored!r}, now {wanted!r}"


def session_info(config: GenerateConfig, shard: int) -> SessionInfo:
    push = config.push
    panda = push.scene is SceneKind.PANDA
    ids = config.shard_push_ids(shard)
    # One settings entry only: protobuf serialises a map in an unspecified order, and the shards
    # must be byte-identical between runs.
    settings = {"sim": json.dumps({"generation": config.to_dict(), "shard": shard,
                                   "versions": _provenance()}, sort_keys=True)}
    return SessionInfo(
        robot_model="franka_panda_mjcf" if panda else "slider_pusher",
        controller=("cartesian_velocity_to_joint_impedance_100hz" if panda else "velocity_servo"),
        sample_rate_hz=100.0, source=Source.SIM, lab="mujoco",
        notes=(f"simulated pushes {ids.start}..{ids.stop - 1}, scene {push.scene.value}, contact "
               f"{push.contact.value}, seed {config.seed}"),
        settings=settings)


def write_simulated(rec: Recorder, pushes: Iterable[SimulatedPush]) -> None:
    """Write simulated pushes (events, EE samples, object truth, flags, failure) into ``rec``."""
    for p in pushes:
        with rec.push(p.header, t_start_ns=p.t_start_ns) as w:
            for event in p.events:
                w.add_event(event)
            w.add_ee(p.ee)
            w.add_truth(p.truth)
            for flag in p.quality_flags:
                w.add_quality_flag(flag)
            if p.failure_reason:
                w.fail(p.failure_reason)


def write_shard(path: Path, config: GenerateConfig, shard: int, pushes: list[SimulatedPush]) -> None:
    """Write one shard to a temporary name, then rename it into place."""
    tmp = path.with_name(path.name + ".tmp")
    with Recorder(tmp, session_info(config, shard), overwrite=True) as rec:
        write_simulated(rec, pushes)
    os.replace(tmp, path)


def _count_shard(path: Path, failures: dict[str, int]) -> tuple[int, int]:
    """(pushes, ok pushes) of a finished shard, adding its failure reasons to ``failures``."""
    n = ok = 0
    try:
        for record in iter_pushes(path):
            n += 1
            if record.status is PushStatus.OK:
                ok += 1
            else:
                failures[record.failure_reason or "incomplete"] = failures.get(record.failure_reason or "incomplete", 0) + 1
    except RecordingError as exc:
        raise RecordingError(f"an existing shard cannot be read ({exc})", path=path,
                             hint="delete it and rerun to regenerate it") from exc
    return n, ok


def generate(out_dir: str | Path, config: GenerateConfig, *, workers: int = 0,
             progress: ProgressCallback | None = None) -> GenerateSummary:
    """Simulate ``config.n_pushes`` pushes into ``out_dir`` (resuming if it holds a partial run).

    ``workers`` threads step the simulations (0: all cores). Library code never prints;
    ``progress(done, total)`` is called as shards complete."""
    out_dir = Path(out_dir)
    workers = int(workers) or available_cores()
    if workers < 1:
        raise InputError(f"workers must be >= 1, got {workers}")
    t0 = time.perf_counter()
    _check_or_write_config(out_dir, config)
    failures: dict[str, int] = {}
    counts = {"done": 0, "ok": 0, "written": 0, "resumed": 0, "simulated": 0}
    for tmp in out_dir.glob("shard-*.mcap.tmp"):
        tmp.unlink()  # an interrupted shard: it is simulated again below

    def finished(n: int, n_ok: int) -> None:
        counts["done"] += n
        counts["ok"] += n_ok
        if progress is not None:
            progress(counts["done"], config.n_pushes)

    # One writer thread: shard k is written while shard k+1 simulates (the batch releases the GIL
    # while it steps). At most one shard waits in memory.
    with ThreadPoolExecutor(max_workers=1) as writer:
        pending: Future | None = None
        for shard in range(config.n_shards):
            path = shard_path(out_dir, shard)
            ids = config.shard_push_ids(shard)
            if path.exists():
                n, n_ok = _count_shard(path, failures)
                if n != len(ids):
                    raise RecordingError(f"holds {n} pushes, expected {len(ids)}", path=path,
                                         hint="delete it and rerun to regenerate it")
                counts["resumed"] += 1
                if pending is not None:
                    pending.result()
                    pending = None
                finished(n, n_ok)
                continue
            params = [sample_push_params(config.push, config.seed, i) for i in ids]
            pushes = simulate_pushes(config.push, params, seed=config.seed, nthread=workers)
            for p in pushes:
                if p.failure_reason:
                    failures[p.failure_reason] = failures.get(p.failure_reason, 0) + 1
            if pending is not None:
                pending.result()  # re-raises a failed write
            pending = writer.submit(write_shard, path, config, shard, pushes)
            pending.add_done_callback(lambda f, n=len(pushes), n_ok=sum(p.ok for p in pushes):
                                      f.exception() is None and finished(n, n_ok))
            counts["written"] += 1
            counts["simulated"] += len(ids)
        if pending is not None:
            pending.result()
    return GenerateSummary(out_dir=out_dir, n_pushes=counts["done"], n_ok=counts["ok"],
                           failures=dict(sorted(failures.items())), shards_written=counts["written"],
                           shards_resumed=counts["resumed"], n_simulated=counts["simulated"],
                           seconds=time.perf_counter() - t0, workers=workers)
