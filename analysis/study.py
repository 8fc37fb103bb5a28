"""Studies: many independent evaluations on Dask (dask.distributed), persisted as they arrive.

A Study is a list of tasks (each a JSON-able dict of inputs, numbered), a setup shared by all
(the vehicle and what to evaluate) and an evaluation function named by its import path
("module:function", called as fn(task, setup) -> dict of outputs). `run_study` sends
the tasks to a Dask cluster, a LocalCluster of one single-threaded worker process per core by
default, or an existing cluster by its scheduler's address, unchanged. Workers build and
compile the models themselves from the setup: the compiled-code cache (vifs_sym.cache,
VIFS_CACHE_DIR) is on disk, shared wherever the cluster shares a file system, and so are its
memos (a design, ~5 s to make, loads in ~0.05 s: vifs_sym.cache.memoized). No CasADi Function
is shipped between processes.

Persistence, in the study's directory:
- results.csv, one table: a row per task as it arrives (appended, flushed and synced, so an
  interrupted study loses no finished row; a line torn by a kill mid-write is dropped when the
  table is read), rewritten in task order when the study ends (through a temporary file and a
  rename). Columns: task, the inputs, status ("ok" or "failed"), error (the reason of a
  failure, one line), wall_s, then the outputs. A failed evaluation is a row with its reason,
  not lost.
- manifest.json: the study (command, kind, setup, the grid or the distributions, the seed, the
  number of tasks, the columns), the package versions, and how it ended ("running",
  "interrupted", "complete"), rewritten atomically.
`resume=True` reads both, checks the manifest is the same study, and computes only the tasks
without a row.

Results do not depend on the number of workers or on where a task runs: every random draw of a
task comes from its own seed (numpy SeedSequence(seed).spawn, one child per task, made when the
study is made), and the table is in task order.
"""

from __future__ import annotations

import csv
import hashlib
import importlib
import io
import json
import logging
import os
import platform
import signal
import sys
import threading
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

from .io import atomic_open, write_json

TABLE, MANIFEST = "results.csv", "manifest.json"
CONNECT_TIMEOUT_S = 10.0  # to an existing scheduler (--scheduler)
FIXED = ("status", "error", "wall_s")  # the columns between a study's inputs and outputs


class StudyError(ValueError):
    """A study that cannot be run or resumed as asked (the message says why)."""


@dataclass
class Study:
    kind: str  # "sweep" or "montecarlo"
    evaluate: str  # "module:function", fn(task, setup) -> {output: value}
    setup: dict  # shared by every task: JSON
    tasks: list[dict]  # each {"task": i, input: value, ...}: JSON
    inputs: list[str]  # the tasks' columns, after "task"
    outputs: list[str]  # the evaluation's columns
    describe: dict = field(default_factory=dict)  # the grid or the distributions, the seed

    @property
    def columns(self) -> list[str]:
        return ["task", *self.inputs, *FIXED, *self.outputs]

    def identity(self) -> str:
        """A hash of what the study computes (not how or where): a resume must match it."""
        text = json.dumps({"kind": self.kind, "evaluate": self.evaluate, "setup": self.setup,
                           "tasks": self.tasks, "outputs": self.outputs}, sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclass
class StudyResult:
    directory: Path
    rows: list[dict]  # in task order, values parsed (numbers as float, "" as None)
    computed: int  # tasks computed by this call (the rest were in the table already)
    failed: int
    wall_s: float
    workers: int

    @property
    def table(self) -> Path:
        return self.directory / TABLE


def versions() -> dict:
    from importlib.metadata import PackageNotFoundError, version

    out = {"python": platform.python_version()}
    for name in ("vifs-sym", "casadi", "numpy", "scipy", "dask", "distributed"):
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = None
    return out


# --- the table ---------------------------------------------------------------------------------


def _cell(value) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value)  # round-trips exactly
    return str(value)


def _parse(text: str):
    if text == "":
        return None
    if text in ("True", "False"):
        return text == "True"
    try:
        return int(text)
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        return text


def read_table(path: Path) -> tuple[list[str], list[dict]]:
    """The header and the complete rows of a results table: a last line without its newline
    (torn by a kill mid-write) is dropped."""
    text = Path(path).read_text()
    if text and not text.endswith("\n"):
        text = text[:text.rfind("\n") + 1]
    reader = csv.reader(io.StringIO(text))
    header = next(reader, None)
    if header is None:
        return [], []
    rows = [dict(zip(header, (_parse(c) for c in line), strict=True)) for line in reader
            if len(line) == len(header)]
    return header, rows


def _write_table(path: Path, columns: list[str], rows: list[dict]) -> None:
    """The whole table, in task order, through a temporary file and a rename."""
    with atomic_open(path, "w") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(columns)
        for r in sorted(rows, key=lambda r: r["task"]):
            w.writerow([_cell(r.get(c)) for c in columns])


# --- the worker's side -------------------------------------------------------------------------


def _function(path: str):
    module, _, name = path.partition(":")
    return getattr(importlib.import_module(module), name)


def run_task(evaluate: str, setup: dict, task: dict) -> dict:
    """One task on a worker: its row (inputs, status, error, wall time, outputs). An exception
    of the evaluation is the row's error, not the study's."""
    fn = _function(evaluate)
    t0 = time.perf_counter()
    try:
        out = fn(task, setup)
        status, error = "ok", None
    except Exception as e:  # noqa: BLE001 - any failure of one evaluation is data
        out, status = {}, "failed"
        error = f"{type(e).__name__}: {' '.join(str(e).split())}"[:500]
    return {**task, **out, "status": status, "error": error,
            "wall_s": time.perf_counter() - t0}


# --- the client's side -------------------------------------------------------------------------


def check_resume(directory: Path, study: Study) -> list[dict]:
    """The rows already computed of the same study, or StudyError naming the difference."""
    mpath, tpath = directory / MANIFEST, directory / TABLE
    if not mpath.is_file():
        raise StudyError(f"--resume: {str(directory)!r} has no {MANIFEST}; expected the "
                         "directory of an earlier run of this study")
    old = json.loads(mpath.read_text())
    if old.get("identity") != study.identity():
        command = " ".join(old.get("command", []))
        raise StudyError(f"--resume: {str(directory)!r} holds another study "
                         f"({old.get('kind')}, {old.get('n_tasks')} tasks, command "
                         f"{command!r}); expected the same study's command")
    if not tpath.is_file():
        return []
    header, rows = read_table(tpath)
    if header and header != study.columns:
        raise StudyError(f"--resume: the columns of {str(tpath)!r} are not this study's")
    return rows


def _manifest(study: Study, status: str, rows: int, extra: dict | None = None) -> dict:
    return {"kind": study.kind, "identity": study.identity(), "command": sys.argv,
            "status": status, "rows": rows, "n_tasks": len(study.tasks),
            "evaluate": study.evaluate, "setup": study.setup, **study.describe,
            "columns": study.columns, "versions": versions(),
            "written": datetime.now(UTC).isoformat(timespec="seconds"),
            **(extra or {})}


@contextmanager
def _children_ignore_sigint():
    """Processes started inside ignore SIGINT for their life: an ignored signal stays ignored
    across exec, and Python then installs no handler of its own. Ctrl-C at a terminal reaches
    the whole process group; only the study's own process is to stop on it (and close the
    cluster), not every worker with a traceback of its own. (A SIGINT in the second the
    workers take to start is lost; the next one stops the study.)"""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def default_workers() -> int:
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
               else os.cpu_count() or 1)


def run_study(study: Study, directory, workers: int | None = None,
              scheduler: str | None = None, resume: bool = False, progress=None,
              on_row=None) -> StudyResult:
    """Run the study's missing tasks on Dask and persist every row as it arrives (module
    docstring). workers: the LocalCluster's processes (default: one per core); scheduler: the
    address of an existing cluster instead (its workers must import vifs_sym). progress:
    callback(done, total, note); on_row(client, done): called after each row (tests use it to
    kill a worker mid-study). A KeyboardInterrupt stops the study with the finished rows kept
    and the manifest saying "interrupted", then propagates; any other error leaves it saying
"failed". A task whose evaluation raises, or that kills every worker it runs on (Dask's
KilledWorker), is a failed row with the reason."""
    from dask.distributed import Client, LocalCluster, as_completed

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    tpath = directory / TABLE
    done_rows = check_resume(directory, study) if resume else []
    done = {r["task"] for r in done_rows}
    todo = [t for t in study.tasks if t["task"] not in done]
    rows = list(done_rows)
    # the table as it stands (complete lines only), then rows appended to it
    _write_table(tpath, study.columns, rows)
    write_json(directory / MANIFEST, _manifest(study, "running", len(rows)))
    t0, computed, failed_now = time.perf_counter(), 0, 0
    cluster = client = None
    status, n_workers = "failed", 0
    try:
        if todo:
            if scheduler is None:
                n = min(workers or default_workers(), len(todo))
                # quiet: a restarted worker is the runner's business, not the user's
                with _children_ignore_sigint():
                    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                           dashboard_address=None, silence_logs=logging.ERROR)
                client = Client(cluster)
            else:
                try:
                    client = Client(scheduler, timeout=CONNECT_TIMEOUT_S)
                except (OSError, TimeoutError, ValueError) as e:
                    raise StudyError(f"--scheduler {scheduler}: no Dask scheduler answered "
                                     f"there ({' '.join(str(e).split())[:200]}); expected the "
                                     "address of a running one, e.g. tcp://host:8786") from None
            futures = {client.submit(run_task, study.evaluate, study.setup, t, pure=False,
                                     key=f"{study.kind}-{study.identity()}-{t['task']}"): t
                       for t in todo}
            with open(tpath, "a", newline="") as f:
                writer = csv.writer(f, lineterminator="\n")
                for fut in as_completed(futures):
                    try:
                        row = fut.result()
                    except Exception as e:  # noqa: BLE001 - e.g. KilledWorker: the task
                        # killed every worker that ran it (a crash, the memory): its row says so
                        row = {**futures[fut], "status": "failed", "wall_s": None,
                               "error": f"{type(e).__name__}: {' '.join(str(e).split())}"[:500]}
                    writer.writerow([_cell(row.get(c)) for c in study.columns])
                    f.flush()
                    os.fsync(f.fileno())
                    rows.append(row)
                    computed += 1
                    failed_now += row["status"] != "ok"
                    if progress is not None:
                        progress(len(rows), len(study.tasks),
                                 f"{failed_now} failed" if failed_now else None)
                    if on_row is not None:
                        on_row(client, computed)
        status = "complete"
    except KeyboardInterrupt:
        status = "interrupted"
        raise
    finally:
        if client is not None:
            try:
                n_workers = len(client.scheduler_info()["workers"])
            except Exception:  # noqa: BLE001 - a cluster going down: the count is only a report
                pass
            client.close()
        if cluster is not None:
            cluster.close()
        _, kept = read_table(tpath)
        _write_table(tpath, study.columns, kept)
        write_json(directory / MANIFEST, _manifest(
            study, status, len(kept), {"wall_s": time.perf_counter() - t0,
                                       "computed_this_run": computed}))
    parsed = sorted(read_table(tpath)[1], key=lambda r: r["task"])
    return StudyResult(directory=directory, rows=parsed, computed=computed,
                       failed=sum(r["status"] != "ok" for r in parsed),
                       wall_s=time.perf_counter() - t0, workers=n_workers)


def task_seeds(seed: int, n: int) -> list[int]:
    """n independent per-task seeds from one study seed (SeedSequence.spawn)."""
    import numpy as np

    return [int(s.generate_state(1)[0]) for s in np.random.SeedSequence(seed).spawn(n)]


__all__ = ["FIXED", "MANIFEST", "TABLE", "Study", "StudyError", "StudyResult", "check_resume",
           "read_table",
           "run_study", "run_task", "task_seeds", "versions"]
