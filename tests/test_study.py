"""Studies on Dask (analysis.study, sweep, montecarlo; vifs sweep, vifs montecarlo): the same rows
on 1 and 2 workers, every row despite a worker killed mid-study, --resume after SIGINT computes
only what is missing, and the statistics and replays they report."""

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from analysis.cli import main
from analysis.montecarlo import make_montecarlo, wilson_interval
from analysis.study import FIXED, read_table, run_study
from analysis.sweep import make_sweep, parse_vary, points

VARY = dict([parse_vary("wing.length_mm=8:11:6"), parse_vary("kinematics.frequency_hz=140,160")])


def _outputs(rows):
    """The rows without what depends on where and when they ran."""
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]


# --- the pieces ------------------------------------------------------------------------------


def test_grid_and_sample_points():
    pts = points(VARY, None, 0)
    assert len(pts) == 12
    assert pts[0] == {"wing.length_mm": 8.0, "kinematics.frequency_hz": 140.0}
    assert pts[1] == {"wing.length_mm": 8.0, "kinematics.frequency_hz": 160.0}
    assert pts[-1]["wing.length_mm"] == pytest.approx(11.0)
    a, b = points(VARY, 50, 7), points(VARY, 50, 7)
    assert a == b and a != points(VARY, 50, 8)
    assert all(8 <= p["wing.length_mm"] <= 11 for p in a)
    assert {p["kinematics.frequency_hz"] for p in a} == {140.0, 160.0}


@pytest.mark.parametrize("text, message", [
    ("wing.length_mm", "is not of the form"), ("wing.length_mm=3:2:4", "expected A < B"),
    ("wing.length_mm=1:2:1", ">= 2 points"), ("wing.length_mm=1,x", "'x' is not a number"),
    ("wing.length_mm=1,1", "listed twice")])
def test_bad_vary_is_refused_with_what_was_expected(text, message):
    with pytest.raises(ValueError, match=message):
        parse_vary(text)


def test_wilson_interval_matches_published_values():
    """Newcombe (1998), Stat. Med. 17:857, Table I, method 3 (the score interval without
    continuity correction): 81/263 -> 0.2553-0.3662, 15/148 -> 0.0624-0.1605, 0/20 ->
    0-0.1611, 1/29 -> 0.0061-0.1718."""
    for (k, n), (lo, hi) in {(81, 263): (0.2553, 0.3662), (15, 148): (0.0624, 0.1605),
                             (0, 20): (0.0, 0.1611), (1, 29): (0.0061, 0.1718)}.items():
        got = wilson_interval(k, n)
        assert got == pytest.approx((lo, hi), abs=6e-5)


def test_a_torn_last_line_is_dropped(tmp_path):
    p = tmp_path / "results.csv"
    p.write_text("task,a,status\n0,1.5,ok\n1,2.5,ok\n2,3.")
    header, rows = read_table(p)
    assert header == ["task", "a", "status"]
    assert [r["task"] for r in rows] == [0, 1] and rows[1]["a"] == 2.5


# --- on a cluster ----------------------------------------------------------------------------


def test_one_and_two_workers_give_the_same_table_and_a_killed_worker_loses_no_row(tmp_path):
    study = make_sweep("blowfly_mfi", [], VARY, "forces")
    one = run_study(study, tmp_path / "one", workers=1)
    assert one.workers == 1 and one.computed == 12

    killed = []

    def kill_one(client, done):
        if done == 2 and not killed:  # mid-study: a worker process dies without warning
            pids = client.run(os.getpid)
            pid = sorted(pids.values())[0]
            os.kill(pid, signal.SIGKILL)
            killed.append(pid)

    two = run_study(study, tmp_path / "two", workers=2, on_row=kill_one)
    assert killed and two.computed == 12
    assert _outputs(one.rows) == _outputs(two.rows)
    assert [r["task"] for r in two.rows] == list(range(12))
    ok = [r for r in two.rows if r["status"] == "ok"]
    assert len(ok) >= 10  # the 11 mm wing with Q = 3 is refused by the preset's checks
    # the evaluations are the model's: longer wings at the same frequency lift more
    f140 = [r["vertical_force_to_weight"] for r in ok if r["kinematics.frequency_hz"] == 140]
    assert np.all(np.diff(f140) > 0)
    failed = [r for r in two.rows if r["status"] == "failed"]
    assert all(r["error"] for r in failed)
    man = json.loads((tmp_path / "two" / "manifest.json").read_text())
    assert man["status"] == "complete" and man["rows"] == 12
    assert man["versions"]["dask"] and man["vary"]["wing.length_mm"]["n"] == 6
    header, _ = read_table(tmp_path / "two" / "results.csv")
    assert header == ["task", *VARY, *FIXED, *study.outputs]


def test_an_existing_cluster_runs_the_study_unchanged(tmp_path):
    """--scheduler ADDRESS: the same rows on a cluster the study did not start (it is left
    running)."""
    from dask.distributed import LocalCluster

    study = make_sweep("blowfly_mfi", [], dict([parse_vary("wing.length_mm=9,10")]), "forces")
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster:
        r = run_study(study, tmp_path / "s", scheduler=cluster.scheduler_address)
        assert r.computed == 2 and r.workers == 1
        assert len(cluster.workers) == 1
    local = run_study(study, tmp_path / "l", workers=1)
    assert _outputs(r.rows) == _outputs(local.rows)


def test_resume_after_sigint_computes_only_the_missing_rows(tmp_path):
    out = tmp_path / "sweep"
    cmd = [*VIFS, "sweep", "--vary", "wing.length_mm=8:10:16",
           "--vary", "kinematics.frequency_hz=150,160", "--eval", "forces", "--workers", "1",
           "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    table = out / "results.csv"
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        if table.is_file() and len(read_table(table)[1]) >= 3:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    kept = len(read_table(table)[1])
    assert 3 <= kept < 32, err
    assert "--resume" in err
    assert json.loads((out / "manifest.json").read_text())["status"] == "interrupted"
    assert not list(out.glob(".*.tmp"))

    done = subprocess.run(cmd + ["--resume", "--json"], capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr
    # nothing on stderr (--json): no Dask log ("Failed to communicate with scheduler during
    # heartbeat", a traceback, was seen with exit 0)
    assert done.stderr == ""
    rec = json.loads(done.stdout)
    assert rec["computed"] == 32 - kept
    rows = read_table(table)[1]
    assert [r["task"] for r in rows] == list(range(32))
    assert json.loads((out / "manifest.json").read_text())["status"] == "complete"


def test_resume_of_another_study_is_refused(tmp_path, capsys):
    out = str(tmp_path / "s")
    assert main(["sweep", "--vary", "wing.length_mm=9,10", "--eval", "forces", "--workers",
                 "1", "--out", out, "--json"]) == 0
    capsys.readouterr()
    assert main(["sweep", "--vary", "wing.length_mm=9,10.5", "--eval", "forces", "--out", out,
                 "--resume"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "holds another study" in err[0]


@pytest.mark.parametrize("argv, message", [
    (["sweep", "--vary", "wing.lenght_mm=9,10"], "did you mean wing.length_mm"),
    (["sweep", "--vary", "wing.length_mm=9,1e4"], "out of range"),
    (["sweep", "--vary", "body.inertia_mg_mm2=1,2"], "expected a field of one number"),
    (["sweep", "--vary", "wing.length_mm=9,10", "--outputs", "lift"], "not an output"),
    (["montecarlo", "--controller", "lqr,pid"], "expected lqr, mpc"),
    (["montecarlo", "--mismatch-spread", "mass=0.7"], "below 0.5"),
    (["fly", "--replay", "nowhere.json"], "is not a file"),
])
def test_bad_study_options_get_one_line(argv, message, capsys, tmp_path):
    assert main(argv + ["--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err


@pytest.mark.slow
def test_montecarlo_rows_and_a_replay_fly_the_same_run(tmp_path, capsys):
    """Two runs of each controller on the same draws; the worst run's replay file, flown by
    vifs fly --replay, gives the table's peak torque and recovery time to the last bit."""
    out = tmp_path / "mc"
    assert main(["montecarlo", "--runs", "2", "--duration", "0.3", "--workers", "1",
                 "--worst", "1", "--out", str(out), "--json"]) == 0
    rec = json.loads(capsys.readouterr().out)
    s = rec["summary"]
    assert set(s) == {"lqr", "mpc"} and all(v["runs"] == 2 for v in s.values())
    _, rows = read_table(out / "results.csv")
    assert len(rows) == 4
    for run in (0, 1):  # paired: both controllers met the same disturbances
        a, b = (r for r in rows if r["run"] == run)
        assert all(a[k] == b[k] for k in a if k.startswith(("start_", "gust_", "mismatch_")))
        assert abs(a["start_roll"]) <= 15 and abs(a["start_z"]) <= 5
        assert 0 <= a["gust_speed_m_s"] <= 0.3 and abs(a["mismatch_inertia"]) <= 0.1
    replay = Path(rec["worst"][0])
    row = json.loads(replay.read_text())["row"]
    assert main(["fly", "--replay", str(replay), "--json"]) == 0
    flown = json.loads(capsys.readouterr().out)["summary"]
    assert flown["peak_torque_commanded_Nm"] / flown["torque_limit_Nm"] == \
        row["peak_torque_to_limit"]
    assert flown["recovery_time_s"] == row["recovery_time_s"]
    assert main(["fly", "--replay", str(replay), "--start", "roll=1"]) == 2
    assert "given too" in capsys.readouterr().err


def test_montecarlo_draws_are_the_study_seeds():
    a = make_montecarlo("blowfly_mfi", [], 5, ["lqr"], seed=3)
    b = make_montecarlo("blowfly_mfi", [], 5, ["lqr"], seed=3)
    c = make_montecarlo("blowfly_mfi", [], 5, ["lqr"], seed=4)
    assert a.tasks == b.tasks and a.tasks != c.tasks
    assert len({t["seed"] for t in a.tasks}) == 5


@pytest.mark.slow
def test_a_rerun_loop_flies_as_a_loop_built_for_the_run(blowfly):
    """The Monte Carlo's workers build a loop once per structure and rerun it with each run's
    numbers (start, seed, gust, mass and inertia): every run's trajectory and torques are
    those of a loop built for that run alone, to the last bit."""
    from analysis.closed_loop import ClosedLoop
    from analysis.compiled_loop import flight_runner
    from analysis.controllers import compiles_end_to_end
    from analysis.montecarlo import _built, fly_run, scenario_of

    study = make_montecarlo("blowfly_mfi", [], 2, ["lqr", "mpc"], duration=0.2,
                            mismatch_spread={"mass": 0.05, "inertia": 0.1})
    for task in study.tasks:
        sc = scenario_of(task, study.setup)
        assert sc.gust is not None and set(sc.mismatch) == {"mass", "inertia"}
        reused = fly_run(task, study.setup)
        built = _built("blowfly_mfi", [], sc.structure())
        design = (built.loop if compiles_end_to_end(sc) else built).design
        r = flight_runner(ClosedLoop(blowfly, sc, design=design)).fly()
        np.testing.assert_array_equal(reused.log.x, r.log.x)
        np.testing.assert_array_equal(reused.log.torque_commanded, r.log.torque_commanded)
    a, b = (fly_run(t, study.setup).log.x for t in study.tasks[::2])
    assert not np.array_equal(a, b)  # the runs' numbers did change the flights


def test_a_task_that_kills_its_worker_is_a_failed_row(tmp_path, monkeypatch):
    """A task whose process dies (a crash, the memory) on every worker that runs it comes back
    as a failed row with Dask's reason; the other rows are there."""
    from analysis.study import Study

    (tmp_path / "vifs_test_crash.py").write_text(
        "import os\n\ndef evaluate(task, setup):\n"
        "    if task['task'] == 1:\n        os._exit(1)\n    return {'x': 2.0 * task['task']}\n")
    monkeypatch.syspath_prepend(str(tmp_path))  # the workers start with this sys.path
    study = Study(kind="test", evaluate="vifs_test_crash:evaluate", setup={},
                  tasks=[{"task": i} for i in range(3)], inputs=[], outputs=["x"])
    # Dask gives a task up after it killed 4 workers (one here, restarted by its nanny each
    # time). One task at a time on the worker (saturation 1): none other was there to blame
    import dask
    import dask.distributed  # noqa: F401 - its defaults in the config before it is changed

    with dask.config.set({"distributed.scheduler.worker-saturation": 1.0}):
        r = run_study(study, tmp_path / "s", workers=1)
    assert [row["status"] for row in r.rows] == ["ok", "failed", "ok"]
    assert "KilledWorker" in r.rows[1]["error"] and r.rows[2]["x"] == 4.0


def test_an_unreachable_scheduler_is_bad_input(tmp_path, monkeypatch, capsys):
    import analysis.study as study_mod

    monkeypatch.setattr(study_mod, "CONNECT_TIMEOUT_S", 0.5)
    assert main(["sweep", "--vary", "wing.length_mm=9,10", "--eval", "forces",
                 "--scheduler", "tcp://127.0.0.1:9", "--out", str(tmp_path / "s")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert "--scheduler tcp://127.0.0.1:9: no Dask scheduler answered" in err[-1]


# --- hostile input and faults ----------------------------------------------------------------

SMALL = ["sweep", "--vary", "wing.length_mm=9,10", "--eval", "forces"]


def _one_error_line(capsys) -> str:
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("vifs: error: "), captured.err
    return err[0]


@pytest.fixture(scope="module")
def finished_sweep(tmp_path_factory):
    """The directory of a complete two-point sweep, to be copied and damaged."""
    out = tmp_path_factory.mktemp("finished") / "s"
    assert main(SMALL + ["--workers", "1", "--out", str(out), "--json"]) == 0
    return out


DAMAGED = {  # name: (file, how it is damaged: old bytes -> new bytes, what the error says)
    "manifest not JSON": ("manifest.json", lambda b: b[:len(b) // 2], "not JSON"),
    "manifest a list": ("manifest.json", lambda b: b"[" + b + b"]", "a JSON list"),
    "manifest nested": ("manifest.json", lambda b: b"[" * 100_000 + b"]" * 100_000,
                        "nested too deeply"),
    "manifest not UTF-8": ("manifest.json", lambda b: b"\xff\xfe" + b, "not UTF-8"),
    "manifest's command an int": (
        "manifest.json", lambda b: json.dumps({"identity": 1, "command": 7}).encode(),
        "holds another study"),
    "table not UTF-8": ("results.csv", lambda b: b + b"\xc3(\n", "not UTF-8"),
    "table field too long": ("results.csv", lambda b: b + b"2," + b"x" * 200_000 + b"\n",
                             "field larger than field limit"),
    "table with a NUL": ("results.csv", lambda b: b + b"2,\x00\n", "line 4 has 2 fields"),
    "row duplicated": ("results.csv", lambda b: b + b.splitlines(keepends=True)[1],
                       "line 4: a second row of task 0"),
    "row of task 99": ("results.csv", lambda b: b.replace(b"\n1,", b"\n99,"),
                       "task 99 is not one of the study's tasks (0 to 1)"),
    "status maybe": ("results.csv", lambda b: b.replace(b",ok,", b",maybe,", 1),
                     "status 'maybe'; expected ok or failed"),
    "an input changed": ("results.csv", lambda b: b.replace(b"\n0,9.0,", b"\n0,9.5,"),
                         "wing.length_mm = 9.5, where task 0 has 9.0"),
    "a field missing": ("results.csv", lambda b: b.replace(b",ok,", b",", 1),
                        "fields; expected"),
}


@pytest.mark.parametrize("case", list(DAMAGED))
def test_a_damaged_resume_directory_is_refused_and_left_as_it_is(case, finished_sweep,
                                                                 tmp_path, capsys):
    """A manifest or a table that our own writes cannot have made (an atomic rename, rows
    appended whole) is refused in one line naming the file and what is wrong in it, before
    anything starts, and both files are left byte for byte: no row is dropped, duplicated or
    taken for done."""
    import shutil

    name, damage, message = DAMAGED[case]
    out = tmp_path / "s"
    shutil.copytree(finished_sweep, out)
    path = out / name
    damaged = damage(path.read_bytes())
    assert damaged != path.read_bytes()
    path.write_bytes(damaged)
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    assert main(SMALL + ["--out", str(out), "--resume"]) == 2
    line = _one_error_line(capsys)
    assert message in line, line
    assert repr(str(path if "another" not in message else out)) in line, line
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()} == before


def test_a_clean_resume_is_still_taken(finished_sweep, tmp_path, capsys):
    """The checks take the table our own writes make, a torn last line included."""
    import shutil

    out = tmp_path / "s"
    shutil.copytree(finished_sweep, out)
    table = out / "results.csv"
    lines = table.read_text().splitlines(keepends=True)
    table.write_text("".join(lines[:2]) + lines[2][:5])  # row of task 1 torn mid-write
    assert main(SMALL + ["--workers", "1", "--out", str(out), "--resume", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["computed"] == 1
    assert [r["task"] for r in read_table(table)[1]] == [0, 1]


class _Server:
    """A loopback TCP server that is not a Dask scheduler: it accepts and then stays silent,
    sends garbage or an HTTP answer, or announces a first message of 4 GiB (and sends zeros
    after it)."""

    def __init__(self, kind: str):
        import socket
        import threading

        self.kind, self.sock = kind, socket.create_server(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.conns = []
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self):
        import struct

        while True:
            try:
                c, _ = self.sock.accept()
            except OSError:
                return
            self.conns.append(c)
            try:
                if self.kind == "http":
                    c.sendall(b"HTTP/1.0 200 OK\r\nContent-Length: 5\r\n\r\nhello")
                elif self.kind == "garbage":  # a small length, then what does not decode
                    c.sendall(struct.pack("Q", 16) + b"\x93\xff" * 8)
                elif self.kind == "huge":
                    c.sendall(struct.pack("Q", 4 * 2**30) + b"\0" * 2**20)
            except OSError:
                pass

    def close(self):
        for c in [*self.conns, self.sock]:
            c.close()


@pytest.mark.parametrize("kind, message", [
    ("silent", "no Dask scheduler answered there (no answer in 10 s)"),
    ("garbage", "is not a Dask scheduler (its first message does not decode"),
    ("http", "is not a Dask scheduler (it announced a first message of 347176644203015"),
    ("huge", "is not a Dask scheduler (it announced a first message of 4294967296 bytes"),
    ("nothing", "no Dask scheduler answered there ([Errno 111] Connection refused)"),
])
def test_a_scheduler_address_where_no_scheduler_answers_is_bad_input(kind, message, tmp_path):
    """--scheduler at a port where something else listens, or nothing: exit 2 in one line, in
    the connect timeout (10 s), before anything is written; a peer announcing a 4 GiB message
    is refused by what it announced, not read. In a process of its own, so that a hang is a
    timeout here."""
    import socket

    if kind == "nothing":  # a port that was just free, bound and let go: nothing listens there
        server = socket.create_server(("127.0.0.1", 0))
        port = server.getsockname()[1]
    else:
        server = _Server(kind)
        port = server.port
    if kind == "nothing":
        server.close()
    try:
        out = tmp_path / "s"
        t0 = time.monotonic()
        r = subprocess.run([sys.executable, "-m", "analysis.cli", *SMALL, "--scheduler",
                            f"tcp://127.0.0.1:{port}", "--out", str(out)],
                           capture_output=True, text=True, timeout=60)
        took = time.monotonic() - t0
    finally:
        server.close()
    assert r.returncode == 2, r.stderr
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and message in err[0], r.stderr
    assert took < 30  # a hang guard, not a timing: the probe gives up after 10 s
    assert not out.exists()


@pytest.mark.parametrize("address, message", [
    ("ucx://x:1", "expected tcp://HOST:PORT or tls://HOST:PORT"),
    ("127.0.0.1:8786", "expected tcp://HOST:PORT or tls://HOST:PORT"),
    ("tcp://host", "expected tcp://HOST:PORT or tls://HOST:PORT"),
    ("tcp://127.0.0.1:99999", "Port out of range"),
    ("tcp://127.0.0.1:9/path", "expected tcp://HOST:PORT or tls://HOST:PORT"),
    ("TCP://127.0.0.1:9", "expected tcp://HOST:PORT or tls://HOST:PORT"),
    ("tls://127.0.0.1:9", "Dask has no TLS configuration for its client"),
])
def test_a_scheduler_address_of_another_form_is_refused(address, message, tmp_path, capsys):
    assert main(SMALL + ["--scheduler", address, "--out", str(tmp_path / "s")]) == 2
    line = _one_error_line(capsys)
    assert f"--scheduler {address}: " in line and message in line, line
    assert not (tmp_path / "s").exists()


def test_workers_are_capped_by_the_cores_and_the_memory(tmp_path, capsys, monkeypatch):
    """--workers beyond the cores is refused with the cap and why (CPU-bound single-threaded
    evaluations: more processes only share the cores); where the memory holds fewer workers
    than the cores, the memory is the cap, and it is said; and --workers with --scheduler
    (another cluster's workers) is refused."""
    import analysis.study as study_mod

    cores = len(os.sched_getaffinity(0))
    out = str(tmp_path / "s")
    assert main(SMALL + ["--workers", "1024", "--out", out]) == 2
    line = _one_error_line(capsys)
    assert f"--workers 1024: expected at most {cores} ({cores} core(s) here" in line, line
    if cores > 1:
        import psutil

        monkeypatch.setattr(study_mod, "WORKER_MEMORY_B", psutil.virtual_memory().total)
        assert main(SMALL + ["--workers", str(cores), "--out", out]) == 2
        line = _one_error_line(capsys)
        assert "expected at most 1 (" in line and "GiB of memory available" in line, line
        assert study_mod.default_workers() == 1
    assert main(SMALL + ["--workers", "1", "--scheduler", "tcp://127.0.0.1:9", "--out",
                         out]) == 2
    assert "expected --workers only for the local cluster" in _one_error_line(capsys)


# --- signals ---------------------------------------------------------------------------------

# vifs in a process of its own, with the stopping signals at their defaults: vifs keeps an
# ignored signal ignored (nohup), and a test process can hand one on (seen once: SIGINT and
# SIGQUIT ignored at the moment of the fork, as C's system() leaves them while it runs)
VIFS = [sys.executable, "-c", "import signal, sys; signal.signal(signal.SIGINT, "
        "signal.default_int_handler); [signal.signal(s, signal.SIG_DFL) for s in "
        "(signal.SIGTERM, signal.SIGHUP)]; from analysis.cli import main; sys.exit(main())"]


def _group_left(pgid: int) -> list:
    """The live processes of a process group (zombies aside), after a few seconds' grace."""
    import psutil

    deadline = time.monotonic() + 10
    while True:
        left = []
        for p in psutil.process_iter(["pid", "status", "cmdline"]):
            try:
                if os.getpgid(p.pid) == pgid and p.info["status"] != psutil.STATUS_ZOMBIE:
                    left.append(p.info["cmdline"])
            except (ProcessLookupError, psutil.Error):
                pass
        if not left or time.monotonic() > deadline:
            return left
        time.sleep(0.2)


def _signalled_study(argv, out, signum, after_rows=0, again=0, delay=0.0):
    """Run the study, send `signum` to its process group (as a terminal does) once
    manifest.json is written (the cluster then starts) or once `after_rows` rows are in, and
    `delay` s after that, and
    `again` more times 0.2 s apart; (return code, stderr, seconds from the signal to the exit,
    the group's processes left)."""
    proc = subprocess.Popen(VIFS + argv + ["--out", str(out)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    deadline = time.monotonic() + 300
    table = out / "results.csv"
    while time.monotonic() < deadline and proc.poll() is None:
        if (out / "manifest.json").is_file() and (
                not after_rows or len(read_table(table)[1]) >= after_rows):
            break
        time.sleep(0.02)
    time.sleep(delay)
    os.killpg(proc.pid, signum)
    t0 = time.monotonic()
    for _ in range(again):
        time.sleep(0.2)
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signum)
    _, err = proc.communicate(timeout=120)
    return proc.returncode, err, time.monotonic() - t0, _group_left(proc.pid)


def _assert_stopped_cleanly(out, code, err, took, left, signum, again=False):
    # a signal after vifs has said it stopped, while Python exits, kills it by the signal
    # (-signum here; a shell reports both as 128 + signum)
    assert code == 128 + signum or again and code == -signum, err
    assert took < 30, err  # a hang guard: the study stops within seconds, not after its tasks
    assert "Traceback" not in err and "Exception ignored" not in err, err
    assert err.strip().splitlines()[-1] == ("vifs: interrupted" if signum == signal.SIGINT else
                                            f"vifs: terminated ({signal.Signals(signum).name})")
    assert json.loads((out / "manifest.json").read_text())["status"] == "interrupted"
    assert not list(out.glob(".*.tmp"))
    assert not left, left  # no worker, compiler or resource tracker outlives the study


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP])
def test_a_signal_while_the_cluster_starts_stops_the_study(signum, tmp_path):
    """Ctrl-C (the whole group), SIGTERM or SIGHUP while the local cluster starts: the study
    stops at once, exit 128 + the signal, without a traceback (before, the SIGINT was lost
    and the study ran to its end with exit 0; SIGHUP and SIGTERM left an atexit
    AssertionError: Status.init)."""
    out = tmp_path / "s"
    argv = ["sweep", "--vary", "wing.length_mm=9:10:4", "--eval", "forces", "--workers", "2"]
    code, err, took, left = _signalled_study(argv, out, signum)
    _assert_stopped_cleanly(out, code, err, took, left, signum)


def test_ctrl_c_while_tasks_run_keeps_the_rows_and_a_second_one_the_manifest(tmp_path):
    """The issue's sweep, Ctrl-C once the first row is in and again and again while it
    cleans up: it stops within seconds with the rows kept and the manifest "interrupted"
    (before, a second Ctrl-C left it "running")."""
    out = tmp_path / "s"
    argv = ["sweep", "--vary", "wing.length_mm=10:12:6", "--eval", "trim", "--workers", "2"]
    code, err, took, left = _signalled_study(argv, out, signal.SIGINT, after_rows=1, again=3)
    _assert_stopped_cleanly(out, code, err, took, left, signal.SIGINT, again=True)
    kept = read_table(out / "results.csv")[1]
    assert 1 <= len(kept) < 6 and f"{len(kept)} of 6 rows kept" in err


def test_sighup_early_in_a_montecarlo_stops_it(tmp_path):
    """SIGHUP 2 s into a Monte Carlo (before, it was acted on only after every run)."""
    out = tmp_path / "mc"
    argv = ["montecarlo", "--runs", "8", "--workers", "2"]
    code, err, took, left = _signalled_study(argv, out, signal.SIGHUP, delay=2)
    _assert_stopped_cleanly(out, code, err, took, left, signal.SIGHUP)


def test_a_failed_trim_row_says_the_torque_limit_binds_off_the_thorax_resonance():
    """A sweep's point 20 % below the thorax's resonance has no trim, and its row says why: the
    torque limit binds there. Checked independently: without the limit the same vehicle
    trims, needing more than the limit (it said "the vehicle may be too heavy for its wings
    or actuators", where the same vehicle hovers at resonance)."""
    from analysis.sweep import vehicle
    from ocp.trim import TrimError, hover_trim

    ins = vehicle({"species": "blowfly_mfi", "sets": []},
                  {"task": 0, "kinematics.frequency_hz": 120.0, "wing.length_mm": 11.0})
    with pytest.raises(TrimError) as e:
        hover_trim(ins)
    assert ("the torque limit binds: the wingbeat (120 Hz) is 20 % below the thorax's "
            "resonance (150 Hz)") in str(e.value)
    unlimited = hover_trim(ins, torque_limit=False)
    assert unlimited.peak_actuator_torque > unlimited.torque_limit
