"""Running a sweep: the task that runs one case on a worker, and ``run_sweep``.

Execution: the studies' runner (``stokesfil.studies.runner``) on a ``distributed.LocalCluster``
of worker processes (one thread each, all cores by default), or on an existing Dask
scheduler (``scheduler="tcp://host:port"``); the same task function runs in both. The sweep
directory must be visible to the workers under the same absolute path. BLAS/OpenMP threads
are limited to 1 per worker. Cases start longest first.

A case whose file says "running" or "interrupted" (killed mid-run) continues from its last
checkpoint (bit for bit, see ``stokesfil.api.resume``); a completed file without a row is
only summarised; a file holding another configuration is kept and its case reported as
failed; a failed case is recorded with its error message, does not stop the sweep, and is
tried again by the next run of the same sweep.
"""

from __future__ import annotations

import math
import os
import socket
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

from stokesfil.analysis.regimes import classify, flat_diagnostics
from stokesfil.config import ConfigError
from stokesfil.config.errors import exception_text, one_line
from stokesfil.studies.runner import Task, dask_client, limit_threads, run_tasks
from stokesfil.studies.sweep.spec import Case, SweepSpec, load_sweep
from stokesfil.studies.sweep.store import (
    DirLock,
    atomic_write,
    file_status,
    find_file,
    json_bytes,
    prepare_dir,
    row_path,
    stale_row,
    sweep_status,
)
from stokesfil.studies.sweep.tables import write_tables

__all__ = ["SweepOutcome", "run_case", "run_sweep"]


@dataclass
class SweepOutcome:
    """What a call of run_sweep did."""

    out_dir: Path
    n_cases: int
    completed: int
    failed: int
    skipped: int
    computed: int
    wall_time: float
    table: object = None  # pandas DataFrame
    files: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        """Every case completed."""
        return self.failed == 0 and self.completed == self.n_cases


def run_case(task: Mapping) -> dict:
    """Run (or continue, or only summarise) one case; never raises. Returns its row fields.

    task: {"config": resolved config, "path": absolute HDF5 path, "case_id": str}.
    An existing file with status "running"/"interrupted" is continued from its checkpoint,
    a "completed" one is read back; otherwise the run starts fresh. The returned dict has
    status ("completed" or "failed"), error, regime, wall_time (solver seconds), task_time,
    started / finished (Unix time), worker (host:pid), previous_file (the status of the
    case's file when the task began, or "none") and the diagnostics.
    """
    limit_threads()
    started = time.time()
    clock = time.perf_counter()
    row: dict = {
        "status": "failed",
        "error": "",
        "regime": "failed",
        "wall_time": math.nan,
        "started": started,
        "worker": f"{socket.gethostname()}:{os.getpid()}",
        "previous_file": "none",
    }
    path = task["path"]
    result = None
    try:
        from stokesfil.api import simulate

        row["previous_file"] = file_status(Path(path)) or "none"
        result = simulate(task["config"], output=path, resume=True)
        row["wall_time"] = float(result.wall_time)
        if result.status == "completed":
            row["status"] = "completed"
        else:
            row["error"] = one_line(f"run {result.status}: {result.reason or 'no reason given'}")
    except Exception as exc:  # recorded, never raised: one case must not stop the sweep
        row["error"] = exception_text(exc)
    many = result is not None and result.n_fibres > 1
    if result is not None and len(result.t) >= 2:
        try:
            if many:  # the group's numbers (analysis/groups.py)
                from stokesfil.analysis.groups import group_summary as summary
            else:
                from stokesfil.analysis.diagnostics import summary

            for key, value in flat_diagnostics(summary(result)).items():
                row.setdefault(key, value)  # never over the task's own fields
        except Exception as exc:
            if row["status"] == "completed":
                row["status"] = "failed"
                row["error"] = one_line(f"diagnostics failed: {type(exc).__name__}: {exc}")
    # the regimes classify one fibre; a group of fibres is "group" (or "failed")
    if many:
        row["regime"] = "group" if row["status"] == "completed" else "failed"
    else:
        row["regime"] = classify(row, row["status"])
    row["finished"] = time.time()
    row["task_time"] = time.perf_counter() - clock
    return row


def _cost(case: Case) -> float:
    """Rough relative cost of a case (steps x N^2), to start the longest cases first."""
    cfg = case.config
    steps = cfg.run.t_end / cfg.numerics.dt
    return float(steps) * cfg.numerics.n**2


def run_sweep(
    sweep: SweepSpec | str | os.PathLike,
    out_dir: str | os.PathLike,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: bool = False,
    on_case: Callable[[Case, dict], None] | None = None,
    table_every: float = 5.0,
) -> SweepOutcome:
    """Run every unfinished case of a sweep on Dask and write the summary tables.

    sweep: a SweepSpec or the path of SWEEP.toml. out_dir: the sweep directory (created).
    scheduler: address of an existing Dask scheduler (default: a new LocalCluster with
    ``workers`` processes, default all cores, one thread each). progress: a tqdm bar on
    stderr (cases done / failed / remaining). on_case(case, row) is called as each case
    ends. The tables are rebuilt at the end and at most every ``table_every`` seconds.

    Raises ConfigError for bad input (before any case runs). Failed cases do not raise:
    they are recorded (status "failed", error message) and counted in the outcome.
    """
    clock = time.perf_counter()
    spec = sweep if isinstance(sweep, SweepSpec) else load_sweep(sweep)
    if workers is not None and (
        isinstance(workers, bool) or not isinstance(workers, int) or workers < 1
    ):
        raise ConfigError(f"--workers {workers!r}: must be an integer >= 1")
    if workers is not None and scheduler is not None:
        raise ConfigError("--workers sets the size of the local cluster; not with --scheduler")
    out = prepare_dir(out_dir)
    lock = DirLock(out)
    try:
        return _run_locked(spec, out, scheduler, workers, progress, on_case, table_every, clock)
    finally:
        lock.release()


def _run_locked(spec, out, scheduler, workers, progress, on_case, table_every, clock):
    if spec.text is not None:
        atomic_write(out / "sweep.toml", spec.text.encode())
    atomic_write(out / "sweep.json", json_bytes(spec.describe()))
    state = sweep_status(spec, out)
    todo = state["summarise"] + state["resume"] + state["run"]
    stale = state["stale"]
    for case in state["run"]:  # a failed or unreadable file: start that case again
        path = find_file(out, case, None)
        if path.exists():
            path.unlink()
    n_done = len(state["done"])
    counts = {"completed": n_done, "failed": 0}
    files = {"csv": out / "summary.csv", "netcdf": out / "summary.nc"}
    if not todo and not stale:
        table = write_tables(spec, out)
        return SweepOutcome(out, len(spec.cases), n_done, 0, n_done, 0,
                            time.perf_counter() - clock, table, files)  # fmt: skip

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(spec.cases), initial=n_done, unit="case", desc=spec.name,
                   file=sys.stderr, dynamic_ncols=True)  # fmt: skip

    def show(advance: int = 0) -> None:
        if bar is not None:
            left = len(spec.cases) - counts["completed"] - counts["failed"]
            text = f"done={counts['completed']} failed={counts['failed']} remaining={left}"
            bar.set_postfix_str(text, refresh=not advance)
            if advance:
                bar.update(advance)

    show()
    last_table = time.perf_counter()

    def record(case: Case, row: dict) -> None:
        nonlocal last_table
        path = find_file(out, case, None)
        full = {
            "case_id": case.case_id,
            "index": case.index,
            "hash": case.hash,
            "file": os.path.relpath(path, out),
            "coords": case.coords,
            "params": case.params,
            **row,
        }
        atomic_write(row_path(out, case), json_bytes(full))
        counts["completed" if row["status"] == "completed" else "failed"] += 1
        show(advance=1)
        if on_case is not None:
            on_case(case, full)
        if time.perf_counter() - last_table > table_every:
            write_tables(spec, out, netcdf=False)
            last_table = time.perf_counter()

    try:
        for case in stale:  # never overwritten: the user decides what to do with it
            record(case, stale_row(out, case))
        if todo:
            with dask_client(scheduler, workers) as client:
                _run_cases(client, spec, out, todo, record)
    finally:
        if bar is not None:
            bar.close()
        table = write_tables(spec, out)
    computed = counts["completed"] + counts["failed"] - n_done
    return SweepOutcome(
        out,
        len(spec.cases),
        counts["completed"],
        counts["failed"],
        n_done,
        computed,
        time.perf_counter() - clock,
        table,
        files,
    )


def _run_cases(client, spec: SweepSpec, out: Path, todo: list[Case], record) -> None:
    """Run the cases on the client's workers, longest first; record(case, row) as each ends."""
    order = sorted(todo, key=_cost, reverse=True)  # longest first: a shorter makespan
    tasks = []
    for rank, case in enumerate(order):
        job = {"config": case.config, "path": str(find_file(out, case, None)),
               "case_id": case.case_id}  # fmt: skip
        tasks.append(Task(case.case_id, run_case, (job,), priority=len(order) - rank))
    by_key = {case.case_id: case for case in order}

    def on_done(task: Task, row: object, error: BaseException | None) -> None:
        if error is not None:  # the worker died (KilledWorker) or the task vanished
            row = {"status": "failed", "error": exception_text(error), "regime": "failed"}
        record(by_key[task.key], row)

    run_tasks(client, tasks, on_done, prefix=f"stokesfil-{spec.name}")
