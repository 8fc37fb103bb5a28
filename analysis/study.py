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
  "interrupted", "failed", "complete"), rewritten atomically.
`resume=True` reads both, checks the manifest is the same study and every row is one of its
tasks, once, with its inputs and a status (a damaged file is refused, StudyError naming the file
and the row, and left as it is), and computes only the tasks without a row.

Signals: SIGINT, SIGTERM and SIGHUP are blocked in every process and thread the local cluster
starts (the mask is inherited, across exec too), so Ctrl-C at a terminal, which reaches the whole
process group, stops only the study's own process, which then closes the cluster; and they are
held while the cluster starts (a worker has START_TIMEOUT_S) and while it is closed (bounded by
CLOSE_TIMEOUT_S), and acted on right after, so that neither is cut in half (a half-started
LocalCluster fails Dask's exit-time close with a traceback).

Results do not depend on the number of workers or on where a task runs: every random draw of a
task comes from its own seed (numpy SeedSequence(seed).spawn, one child per task, made when the
study is made), and the table is in task order.
"""

from __future__ import annotations

import contextlib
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

from vifs_sym.params import shown

from .io import atomic_open, write_json

TABLE, MANIFEST = "results.csv", "manifest.json"
CONNECT_TIMEOUT_S = 10.0  # to an existing scheduler (--scheduler)
START_TIMEOUT_S = 60.0  # for a local worker to start
CLOSE_TIMEOUT_S = 5.0  # for the client and the cluster to close: past it, workers are killed
STATUSES = ("ok", "failed")
# A worker's resident memory, with margin: measured peaks of ~410 MB (a Monte Carlo worker, its
# loop designed and compiled) and ~260 MB (a stability sweep's), psutil, on the 2-core machine.
WORKER_MEMORY_B = 500 * 2**20
MAX_HANDSHAKE_B = 64 * 2**10  # a scheduler's first message: 58 bytes (distributed 2026.11)
STOP_SIGNALS = tuple(getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP")
                     if hasattr(signal, n))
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


def _lines(path: Path) -> list[list[str]]:
    """The table's complete lines, split: a last line without its newline (torn by a kill
    mid-write) is dropped. UnicodeDecodeError or csv.Error (with the line's number) where the
    file is not a UTF-8 CSV table."""
    text = Path(path).read_text(encoding="utf-8")
    if text and not text.endswith("\n"):
        text = text[:text.rfind("\n") + 1]
    reader = csv.reader(io.StringIO(text))
    try:
        return list(reader)
    except csv.Error as e:  # e.g. a field over csv's limit of 131072 characters, a NUL
        raise csv.Error(f"line {reader.line_num}: {e}") from None


def read_table(path: Path) -> tuple[list[str], list[dict]]:
    """The header and the complete rows of a results table (a torn last line dropped)."""
    lines = _lines(path)
    if not lines:
        return [], []
    header = lines[0]
    rows = [dict(zip(header, (_parse(c) for c in line), strict=True)) for line in lines[1:]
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


def _damaged(path: Path, what: str) -> StudyError:
    return StudyError(f"--resume: {str(path)!r} is damaged: {what}; it is left as it is (move it "
                      "away, or mend it, to go on)")


def _read_manifest(path: Path) -> dict:
    try:
        old = json.loads(path.read_bytes().decode("utf-8"))
    except UnicodeDecodeError as e:
        raise _damaged(path, f"not UTF-8 text (byte {e.start})") from None
    except json.JSONDecodeError as e:
        raise _damaged(path, f"not JSON ({e})") from None
    except RecursionError:
        raise _damaged(path, "JSON nested too deeply") from None
    if not isinstance(old, dict):
        raise _damaged(path, f"a JSON {type(old).__name__}; expected an object") from None
    return old


def _check_rows(path: Path, study: Study, lines: list[list[str]]) -> list[dict]:
    """The table's rows, each checked to be one of the study's tasks, once, with the task's
    inputs and a status; StudyError naming the line otherwise. (A damaged table is refused,
    not mended: our own writes cannot make one, so something else did, and dropping or
    recomputing its rows would hide what.)"""
    tasks = {t["task"]: t for t in study.tasks}
    rows, seen = [], set()
    for n, line in enumerate(lines[1:], 2):
        if len(line) != len(study.columns):
            raise _damaged(path, f"line {n} has {len(line)} fields; expected "
                                 f"{len(study.columns)}")
        row = dict(zip(study.columns, (_parse(c) for c in line), strict=True))
        task = row["task"]
        if type(task) is not int or task not in tasks:
            raise _damaged(path, f"line {n}: task {shown(task, 60)} is not one of the study's "
                                 f"tasks (0 to {len(tasks) - 1})")
        if task in seen:
            raise _damaged(path, f"line {n}: a second row of task {task}")
        if row["status"] not in STATUSES:
            raise _damaged(path, f"line {n}: status {shown(row['status'], 60)}; expected "
                                 f"{' or '.join(STATUSES)}")
        for k in study.inputs:
            if row[k] != tasks[task][k]:
                raise _damaged(path, f"line {n}: {k} = {shown(row[k], 60)}, where task {task} has "
                                     f"{tasks[task][k]!r}")
        seen.add(task)
        rows.append(row)
    return rows


def check_resume(directory: Path, study: Study) -> list[dict]:
    """The rows already computed of the same study, or StudyError naming the difference, or
    the damaged file and what is wrong in it (both files are left as they are)."""
    mpath, tpath = directory / MANIFEST, directory / TABLE
    if not mpath.is_file():
        raise StudyError(f"--resume: {str(directory)!r} has no {MANIFEST}; expected the "
                         "directory of an earlier run of this study")
    old = _read_manifest(mpath)
    if old.get("identity") != study.identity():
        command = old.get("command")
        if isinstance(command, list):
            command = " ".join(str(c) for c in command)
        raise StudyError(f"--resume: {str(directory)!r} holds another study "
                         f"({shown(old.get('kind'), 60)}, {shown(old.get('n_tasks'), 60)} "
                         f"tasks, command {shown(command, 200)}); expected the same study's "
                         "command")
    if not tpath.is_file():
        return []
    try:
        lines = _lines(tpath)
    except UnicodeDecodeError as e:
        raise _damaged(tpath, f"not UTF-8 text (byte {e.start})") from None
    except csv.Error as e:
        raise _damaged(tpath, f"not a CSV table ({e})") from None
    if not lines:
        return []
    if lines[0] != study.columns:
        raise StudyError(f"--resume: the columns of {str(tpath)!r} are not this study's")
    return _check_rows(tpath, study, lines)


def _manifest(study: Study, status: str, rows: int, extra: dict | None = None) -> dict:
    return {"kind": study.kind, "identity": study.identity(), "command": sys.argv,
            "status": status, "rows": rows, "n_tasks": len(study.tasks),
            "evaluate": study.evaluate, "setup": study.setup, **study.describe,
            "columns": study.columns, "versions": versions(),
            "written": datetime.now(UTC).isoformat(timespec="seconds"),
            **(extra or {})}


@contextmanager
def _signals_held():
    """SIGINT, SIGTERM and SIGHUP wait while the block runs and are acted on when it ends, by
    the handlers in place then (module docstring). Blocked in this thread (pthread_sigmask), so
    threads and processes started inside inherit the block; and a Python handler is replaced
    by one that notes the signal, for a thread started before that takes it."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    held = []
    previous = {sig: signal.signal(sig, lambda signum, frame: held.append(signum))
                for sig in STOP_SIGNALS if callable(signal.getsignal(sig))}
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        signal.pthread_sigmask(signal.SIG_SETMASK, mask)  # a pending signal is handled here
        for sig in held[:1]:
            signal.raise_signal(sig)


def default_workers() -> int:
    return min(_cores(), _memory_cap()[0])


def _cores() -> int:
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
               else os.cpu_count() or 1)


def _memory_cap() -> tuple[int, int]:
    """(workers the available memory holds, the available memory in bytes)."""
    import psutil  # a dependency of dask.distributed

    available = psutil.virtual_memory().available
    return max(1, available // WORKER_MEMORY_B), available


def check_workers(n: int | None, scheduler: str | None = None) -> None:
    """StudyError where the local cluster cannot have n workers: more than the cores (each
    evaluation is CPU-bound and single-threaded: more processes only share the cores) or than
    the available memory holds at WORKER_MEMORY_B each."""
    if n is None:
        return
    if scheduler is not None:
        raise StudyError(f"--workers {n}: the workers of --scheduler {scheduler} are that "
                         "cluster's; expected --workers only for the local cluster")
    cores, (by_memory, available) = _cores(), _memory_cap()
    if n > min(cores, by_memory):
        why = (f"{cores} core(s) here, each worker a single-threaded process" if cores <= by_memory
               else f"{available / 2**30:.1f} GiB of memory available and a worker needs up to "
                    f"{WORKER_MEMORY_B / 2**20:.0f} MiB")
        raise StudyError(f"--workers {n}: expected at most {min(cores, by_memory)} ({why})")


def check_scheduler(address: str, timeout: float | None = None) -> None:
    """StudyError unless `address` is tcp:// or tls:// HOST:PORT and a Dask scheduler answers
    there within the timeout: its first message (each side of Dask's protocol sends one on
    connecting) is read by us, bounded in time and size, before Dask's client connects (Dask
    would wait for it without a limit, and allocate whatever length a peer announces)."""
    from urllib.parse import urlsplit

    timeout = CONNECT_TIMEOUT_S if timeout is None else timeout
    shown_address = repr(address)[1:-1]  # escaped, so a newline in it stays one line
    if len(shown_address) > 80:
        shown_address = shown_address[:77] + "..."
    where = f"--scheduler {shown_address}"
    try:
        url = urlsplit(address)
        host, port = url.hostname, url.port
    except ValueError as e:
        raise StudyError(f"{where}: {e}; expected tcp://HOST:PORT or tls://HOST:PORT") from None
    if not address.startswith(("tcp://", "tls://")) or not host or port is None or \
            url.path not in ("", "/") or url.query or url.fragment or url.username:
        raise StudyError(f"{where}: expected tcp://HOST:PORT or tls://HOST:PORT (a Dask "
                         "scheduler's address, e.g. tcp://host:8786)")
    if url.scheme == "tls" and _tls_context() is None:
        raise StudyError(f"{where}: Dask has no TLS configuration for its client; expected "
                         "distributed.comm.tls.client (cert, key) and .ca-file in Dask's config, "
                         "or a tcp:// address")
    try:
        _first_message(url.scheme, host, port, timeout)
    except (OSError, EOFError) as e:
        raise StudyError(f"{where}: no Dask scheduler answered there ({_one_line(e)}); "
                         "expected the address of a running one") from None
    except ValueError as e:
        raise StudyError(f"{where}: what answers there is not a Dask scheduler ({e}); "
                         "expected a Dask scheduler's address") from None


def _one_line(e: BaseException) -> str:
    return " ".join(str(e).split())[:200] or type(e).__name__


def _first_message(scheme: str, host: str, port: int, timeout: float) -> dict:
    """The peer's first message of Dask's protocol, decoded and checked to be a handshake:
    OSError where none comes in the time, EOFError where the connection closes first,
    ValueError saying what came instead."""
    import socket
    import struct

    deadline = time.monotonic() + timeout

    def read(sock, n):
        data = bytearray()
        while len(data) < n:
            left = deadline - time.monotonic()
            try:
                if left <= 0:
                    raise TimeoutError
                sock.settimeout(left)
                chunk = sock.recv(n - len(data))
            except TimeoutError:
                raise TimeoutError(f"no answer in {timeout:g} s") from None
            if not chunk:
                raise EOFError("the connection was closed without an answer")
            data += chunk
        return bytes(data)

    try:
        raw = socket.create_connection((host, port), timeout=timeout)
    except TimeoutError:
        raise TimeoutError(f"no connection in {timeout:g} s") from None
    with raw:
        sock = _tls(raw, host) if scheme == "tls" else raw
        (n,) = struct.unpack("Q", read(sock, 8))  # as Dask reads it
        if n > MAX_HANDSHAKE_B:
            raise ValueError(f"it announced a first message of {n} bytes, where a scheduler's "
                             "is under a hundred")
        data = read(sock, n)
    try:
        from distributed.protocol import loads
        from distributed.protocol.utils import unpack_frames

        first = loads(unpack_frames(data))
    except Exception:  # noqa: BLE001 - whatever does not decode is not a scheduler's message
        raise ValueError(f"its first message does not decode: {shown(data, 60)}") from None
    if not (isinstance(first, dict) and {"compression", "python"} <= set(first)):
        raise ValueError(f"its first message is {shown(first, 60)}")
    return first


def _tls_context():
    """The SSL context Dask's client would use (its config: distributed.comm.tls), or None."""
    from distributed.security import Security

    return Security().get_connection_args("client").get("ssl_context")


def _tls(sock, host: str):
    return _tls_context().wrap_socket(sock, server_hostname=host)


def _local_cluster(n: int):
    """The cluster and its client, started inside _signals_held."""
    from multiprocessing import resource_tracker

    from dask.distributed import Client, LocalCluster

    # Python's resource tracker, which the workers' queues need, unblocks SIGINT and SIGTERM
    # in the thread that first starts it: started here and blocked again, not in the
    # cluster's event loop, which starts the workers
    resource_tracker.ensure_running()
    if threading.current_thread() is threading.main_thread():
        signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
    # quiet: a worker's log (a restart, a heartbeat missed at shutdown) is the runner's
    # business; a failure of the user's is a row
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                           dashboard_address=None, silence_logs=logging.CRITICAL,
                           # its HTTP server on a free port: no "8787 is in use" warning
                           scheduler_kwargs={"dashboard_address": ":0"},
                           # a worker not started in this time is an error: the signals
                           # held while the cluster starts are held no longer than that
                           death_timeout=START_TIMEOUT_S)
    return cluster, Client(cluster)


def _close(client, cluster, interrupted: bool) -> int:
    """Close the client, then the cluster (that order: Dask's exit-time close then finds
    nothing to do); the number of workers the study had. Interrupted, the workers are stopped
    first and what they started (a compiler) is killed: a task cannot be cut short, and a
    worker whose compiler died would carry on and say so. A stopped worker is killed by the
    cluster's close, or after it."""
    import psutil

    n_workers = 0
    if client is not None:
        try:
            n_workers = len(client.scheduler_info()["workers"])
        except Exception:  # noqa: BLE001 - a cluster going down: the count is only a report
            pass
    workers = []
    if interrupted and cluster is not None:
        for pid in (getattr(w, "pid", None) for w in list(cluster.workers.values())):
            if not pid:  # not started, or gone (and psutil.Process(None) is this process)
                continue
            try:
                workers.append(psutil.Process(pid))  # a Nanny's worker process
                workers[-1].suspend()
                _stop_children(workers[-1])
            except psutil.Error:  # gone meanwhile
                pass
    if client is not None:
        with _quiet():
            client.close(timeout=CLOSE_TIMEOUT_S)
    if cluster is not None:
        with _quiet():
            cluster.close(timeout=CLOSE_TIMEOUT_S)
    for w in workers:
        with contextlib.suppress(psutil.Error):
            w.kill()
    return n_workers


def _stop_children(worker) -> None:
    """End what a (suspended) worker started: SIGTERM first, so a compiler's supervisor
    (vifs_sym.cache) kills its compiler and removes its build directory, then SIGKILL for
    whatever is left after a moment, the supervised compiler's own processes included."""
    import psutil

    children = worker.children()
    for child in children:
        with contextlib.suppress(psutil.Error):
            child.terminate()
    _, alive = psutil.wait_procs(children, timeout=2.0)
    for child in alive:
        with contextlib.suppress(psutil.Error):
            for grandchild in child.children(recursive=True):
                grandchild.kill()
            child.kill()


@contextmanager
def _quiet():
    """Dask's loggers at CRITICAL: what they say while a cluster goes down (a worker that
    missed a heartbeat, a comm closed) is not the user's business."""
    log = logging.getLogger("distributed")
    level = log.level
    log.setLevel(logging.CRITICAL)
    try:
        yield
    except (OSError, TimeoutError):  # a cluster that would not close in time: it is left
        pass
    finally:
        log.setLevel(level)


def run_study(study: Study, directory, workers: int | None = None,
              scheduler: str | None = None, resume: bool = False, progress=None,
              on_row=None) -> StudyResult:
    """Run the study's missing tasks on Dask and persist every row as it arrives (module
    docstring). workers: the LocalCluster's processes (default: one per core, as many as the
    memory holds); scheduler: the address of an existing cluster instead (its workers must
    import vifs_sym). progress: callback(done, total, note); on_row(client, done): called after
    each row (tests use it to kill a worker mid-study). Bad input (the workers, the scheduler,
    a resume) is StudyError before anything is written. A KeyboardInterrupt (Ctrl-C, and the
    CLI's SIGTERM and SIGHUP) stops the study with the finished rows kept and the manifest
    saying "interrupted", then propagates; any other error leaves it saying "failed". A task
    whose evaluation raises, or that kills every worker it runs on (Dask's KilledWorker), is a
    failed row with the reason."""
    from dask.distributed import Client, as_completed

    directory = Path(directory)
    check_workers(workers, scheduler)
    if scheduler is not None:
        check_scheduler(scheduler)
    done_rows = check_resume(directory, study) if resume else []
    directory.mkdir(parents=True, exist_ok=True)
    tpath = directory / TABLE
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
                with _signals_held():
                    cluster, client = _local_cluster(min(workers or default_workers(),
                                                         len(todo)))
            else:
                try:
                    client = Client(scheduler, timeout=CONNECT_TIMEOUT_S)
                except (OSError, TimeoutError, ValueError) as e:
                    raise StudyError(f"--scheduler {scheduler}: no Dask scheduler answered "
                                     f"there ({_one_line(e)}); expected the address of a "
                                     "running one, e.g. tcp://host:8786") from None
            futures = {client.submit(run_task, study.evaluate, study.setup, t, pure=False,
                                     key=f"{study.kind}-{study.identity()}-{t['task']}"): t
                       for t in todo}
            with open(tpath, "a", newline="", encoding="utf-8") as f:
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
        # held: a second Ctrl-C here would leave the manifest saying "running"; it is acted
        # on when the cleanup (bounded by CLOSE_TIMEOUT_S) is done
        with _signals_held():
            write_json(directory / MANIFEST, _manifest(study, status, len(rows)))
            n_workers = _close(client, cluster, interrupted=status != "complete")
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
           "check_scheduler", "check_workers", "read_table", "run_study", "run_task",
           "task_seeds", "versions"]
