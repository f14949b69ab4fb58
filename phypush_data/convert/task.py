"""One unit of conversion work, run in a worker process: a few recordings → part files.

A task reads its recordings, writes their per-sample rows (one row group per push) to part files
inside the staging folder, and returns the episode rows, the window rows and mergeable
statistics. The main process only renames part files and assembles the small tables, so the
heavy work (reading MCAP, encoding Parquet) runs on every core.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path


from phypush_data.convert.config import ConvertConfig
from phypush_data.convert.tables import SAMPLES_SCHEMA, batch_tables, windows_table
from phypush_data.dataset.assembly import SAMPLE_STATS
from phypush_data.dataset.manifest import sha256_file
from phypush_data.dataset.stats import Summary, merge_all, summarize
from phypush_data.dataset.storage import RowGroupWriter, write_table
from phypush_data.errors import PhyPushError
from phypush_data.robot.randomization import session_robot

PARTS_DIR = ".parts"


@dataclass(frozen=True)
class Task:
    index: int
    paths: tuple[str, ...]
    staging: str
    config: ConvertConfig
    known_sha256: frozenset[str] = frozenset()


@dataclass
class SourceReport:
    """What happened to one input recording."""

    path: str
    name: str
    sha256: str = ""
    status: str = "converted"  # converted | skipped | already_in_dataset | duplicate
    reason: str = ""
    problems: tuple[str, ...] = ()  # salvage warnings from the reader
    incomplete_push_ids: tuple[int, ...] = ()
    n_pushes: int = 0
    session: dict = field(default_factory=dict)

    def info_entry(self) -> dict:
        return {"name": self.name, "sha256": self.sha256, "n_pushes": self.n_pushes,
                "problems": list(self.problems), "incomplete_push_ids": list(self.incomplete_push_ids),
                **self.session}


@dataclass
class TaskResult:
    index: int
    sources: list[SourceReport]
    episodes: list[dict]  # with "part" (index into parts) and "data_row_group"
    windows_part: str | None  # the task's windows file (relative to the staging folder), if any
    parts: list[str]  # per-sample part files relative to the staging folder, in order
    summaries: dict[str, Summary]
    window_summaries: dict[str, Summary]
    n_samples: int = 0
    bytes_in: int = 0
    cpu_s: float = 0.0  # CPU time the worker spent on this task


def _session_dict(session) -> dict:
    d = {"source": session.source.value, "robot": session.robot_model, "controller": session.controller,
         "lab": session.lab, "sample_rate_hz": session.sample_rate_hz,
         "recording_format_version": session.format_version,
         "recorded_with": session.software_version}
    robot = session_robot(session.settings)  # a simulated session's profile (name, id, values)
    if robot is not None:
        d.update(robot.to_dict())
    return d


def run_task(task: Task) -> TaskResult:
    from phypush_data.recording import read_recording  # the reader is heavy; load it in workers only

    cpu0 = time.process_time()
    staging = Path(task.staging)
    writer = RowGroupWriter(staging, SAMPLES_SCHEMA, lambda k: f"{PARTS_DIR}/task-{task.index:06d}-{k:04d}.parquet",
                            max_file_bytes=task.config.max_file_bytes, make_parents=False)
    sources: list[SourceReport] = []
    episodes: list[dict] = []
    window_rows: list[dict] = []
    summaries: list[dict[str, Summary]] = []
    n_samples = bytes_in = 0
    with writer:
        for path_text in task.paths:
            path = Path(path_text)
            report = SourceReport(path=path_text, name=path.name)
            sources.append(report)
            try:
                bytes_in += path.stat().st_size
                report.sha256 = sha256_file(path)
            except OSError as exc:
                report.status, report.reason = "skipped", f"cannot read file ({exc.strerror or exc})"
                continue
            if report.sha256 in task.known_sha256:
                report.status, report.reason = "already_in_dataset", "same sha256 already converted"
                continue
            try:
                recording = read_recording(path)
            except PhyPushError as exc:
                report.status, report.reason = "skipped", str(exc)
                continue
            except Exception as exc:  # a damaged file must not end a conversion of thousands
                report.status, report.reason = "skipped", f"{path}: unreadable ({type(exc).__name__}: {exc})"
                continue
            report.problems = tuple(recording.integrity.problems)
            report.incomplete_push_ids = tuple(recording.integrity.incomplete_push_ids)
            report.session = _session_dict(recording.session)
            report.n_pushes = len(recording.pushes)
            if not recording.pushes:
                report.status, report.reason = "skipped", "no complete push in the file"
                continue
            batch = batch_tables(recording.pushes, recording.session, recording=path.name,
                                 recording_sha256=report.sha256, config=task.config)
            offset = 0
            for episode, n in zip(batch.episodes, batch.lengths):
                part, row_group = writer.write(batch.samples.slice(offset, n))  # one row group per push
                offset += n
                episode["part"], episode["data_row_group"] = part, row_group
            episodes.extend(batch.episodes)
            window_rows.extend(batch.windows)
            summaries.append(summarize(batch.samples, _SAMPLE_STATS))
            n_samples += batch.samples.num_rows
    windows_part, window_summaries = None, {}
    if window_rows:  # list columns are slow to encode: each worker writes its own windows file
        windows = windows_table(window_rows, task.config.window_length)
        windows_part = f"{PARTS_DIR}/windows-{task.index:06d}.parquet"
        write_table(staging / windows_part, windows)
        window_summaries = summarize(windows, [n for n in windows.column_names if n != "episode_id"])
    return TaskResult(index=task.index, sources=sources, episodes=episodes, windows_part=windows_part,
                      parts=writer.files, summaries=merge_all(summaries), window_summaries=window_summaries,
                      n_samples=n_samples, bytes_in=bytes_in, cpu_s=time.process_time() - cpu0)


_SAMPLE_STATS = list(SAMPLE_STATS)
