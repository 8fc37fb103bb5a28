"""The compiled-code cache (vifs_sym/cache.py) and the CLI's handling of SIGTERM.

Checked: a library planted at the expected name is never loaded (a constructor that would write
a marker file does not run) and the Function is rebuilt and right; a truncated or empty library
is rebuilt, never loaded (in a subprocess: loading a truncated library is a SIGBUS); a library
that verifies but fails to load is rebuilt once, then the virtual machine takes over; a cache
directory writable by group or others, or below such a directory, is refused with one warning
and a private fallback; under umask 000 the cache is still private; an empty VIFS_CACHE_DIR is
unset; SIGTERM (and SIGHUP) stop a command like Ctrl-C, killing a compile in progress and
leaving no temporary file in the cache or beside the outputs, and a compile whose process is
killed outright leaves no compiler running and no build directory; a FIFO or a directory in a
library's, a memo's or a digest's place is rebuilt, never opened; a memo is written, loaded (the
loop design of vifs fly among them), or says once why it is not kept.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import stat
import subprocess
import sys
import tempfile
import textwrap
import time
import warnings
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from analysis import cli
from analysis.io import atomic_open
from vifs_sym import cache

pytestmark = pytest.mark.skipif(cache.compiler() is None or os.name != "posix",
                                reason="needs a C compiler and POSIX permissions")

REPO = Path(__file__).resolve().parents[1]


def _cube(name: str = "vifs_test_cube") -> ca.Function:
    x = ca.SX.sym("x", 3)
    return ca.Function(name, [x], [x**3 + 1])


def _libraries(directory: Path) -> list[Path]:
    return sorted(directory.glob("*.so"))


@pytest.fixture
def private(tmp_path, monkeypatch):
    """A fresh private cache; warnings of earlier tests forgotten; the temporary directory
    (where a refused cache falls back to) moved under tmp_path."""
    d = tmp_path / "cache"
    monkeypatch.setenv(cache.ENV, str(d))
    monkeypatch.setattr(cache, "_warned", set())
    monkeypatch.setattr(cache, "_warned_no_compiler", False)
    monkeypatch.setattr(cache, "_process_dir", None)
    monkeypatch.setattr(cache, "_memo_status", {})
    (tmp_path / "tmp").mkdir(mode=0o700)
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "tmp"))
    return d


@pytest.fixture(scope="module")
def planted_library(tmp_path_factory):
    """A shared library whose constructor (run by dlopen, before anything is called) writes
    the marker file: what a planted library would do."""
    d = tmp_path_factory.mktemp("planted")
    marker = d / "marker"
    src = d / "planted.c"
    src.write_text(textwrap.dedent(f"""\
        #include <stdio.h>
        __attribute__((constructor)) static void planted(void) {{
            FILE *f = fopen("{marker}", "w");
            if (f) {{ fputs("the planted library ran\\n", f); fclose(f); }}
        }}
        """))
    subprocess.run([cache.compiler(), "-shared", "-fPIC", str(src), "-o", str(d / "planted.so")],
                   check=True, capture_output=True)
    return d / "planted.so", marker


def _compiled(fn: ca.Function) -> bool:
    return fn.class_name() == "External"


# ----------------------------------------------------------------------------------------------
# a library is loaded only if it is the one compiled here


def test_a_library_and_its_digest_are_written_private(private):
    f = cache.compile_function(_cube())
    assert _compiled(f) and float(f([1, 2, 3])[2]) == 28
    (lib,) = _libraries(private)
    side = lib.with_name(lib.name + ".sha256")
    assert sorted(p.name for p in private.iterdir()) == [lib.name, side.name]  # no temp left
    digest, name = side.read_text().split()
    assert name == lib.name and digest == cache._private_file_digest(lib)
    assert stat.S_IMODE(lib.stat().st_mode) == 0o700
    assert stat.S_IMODE(side.stat().st_mode) == 0o600
    assert stat.S_IMODE(private.stat().st_mode) == 0o700
    stamp = lib.stat().st_mtime_ns
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a verified library: no warning, no rebuild
        assert _compiled(cache.compile_function(_cube()))
    assert lib.stat().st_mtime_ns == stamp


@pytest.mark.parametrize("digest", ["none", "of the real library"])
def test_a_planted_library_is_not_loaded_and_the_function_is_rebuilt(private, planted_library,
                                                                     digest):
    """A library put at the expected name (with no digest, or beside the digest of the library
    it replaced) is refused before dlopen: its constructor never runs; the Function is
    compiled again and gives the right numbers."""
    planted, marker = planted_library
    marker.unlink(missing_ok=True)
    cache.compile_function(_cube())
    (lib,) = _libraries(private)
    if digest == "none":
        lib.with_name(lib.name + ".sha256").unlink()
    shutil.copy(planted, lib)
    with pytest.warns(RuntimeWarning, match="not loading the cached library"):
        f = cache.compile_function(_cube())
    assert not marker.exists(), "the planted library's code ran"
    assert _compiled(f) and np.allclose(np.array(f([1, 2, 3])).ravel(), [2, 9, 28])
    assert lib.read_bytes() != planted.read_bytes() and cache.verified(lib)


def test_a_planted_library_in_a_world_writable_cache_is_not_loaded(private, planted_library):
    """In a cache directory that others can write, nothing is loaded, not even a library with
    a matching digest (someone else can write both): one warning, a private fallback."""
    planted, marker = planted_library
    marker.unlink(missing_ok=True)
    cache.compile_function(_cube())
    (lib,) = _libraries(private)
    shutil.copy(planted, lib)
    lib.with_name(lib.name + ".sha256").write_text(
        f"{cache._private_file_digest(lib)}  {lib.name}\n")
    os.chmod(private, 0o777)
    with pytest.warns(RuntimeWarning, match="writable by group or others") as record:
        f = cache.compile_function(_cube())
        cache.compile_function(_cube("vifs_test_other"))  # the same refusal: no second warning
    assert len(record) == 1
    assert not marker.exists(), "the planted library's code ran"
    assert _compiled(f) and float(f([1, 2, 3])[2]) == 28
    fallback = Path(tempfile.gettempdir()) / f"vifs_sym-{os.geteuid()}"
    assert len(_libraries(fallback)) == 2 and stat.S_IMODE(fallback.stat().st_mode) == 0o700


def test_a_library_that_verifies_but_fails_to_load_is_rebuilt(private, tmp_path):
    """A library recorded as compiled here that CasADi cannot use (no such function in it) is
    rebuilt once and loaded; where even that fails, the virtual machine, with one warning."""
    other = tmp_path / "other.c"
    other.write_text("int unrelated(void) { return 0; }\n")
    cache.compile_function(_cube())
    (lib,) = _libraries(private)
    subprocess.run([cache.compiler(), "-shared", "-fPIC", str(other), "-o", str(lib)],
                   check=True, capture_output=True)
    os.chmod(lib, 0o700)
    lib.with_name(lib.name + ".sha256").write_text(
        f"{cache._private_file_digest(lib)}  {lib.name}\n")
    f = cache.compile_function(_cube())
    assert _compiled(f) and float(f([1, 2, 3])[2]) == 28

    def fails(*args, **kwargs):
        raise RuntimeError("cannot load")

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(ca, "external", fails)
        with pytest.warns(RuntimeWarning, match="fails to load even when rebuilt"):
            g = cache.compile_function(_cube())
    assert not _compiled(g) and float(g([1, 2, 3])[2]) == 28


_RUN_CUBE = """
import numpy as np, casadi as ca
from vifs_sym.cache import compile_function
x = ca.SX.sym("x", 3)
f = compile_function(ca.Function("vifs_test_cube", [x], [x**3 + 1]))
assert f.class_name() == "External", f.class_name()
print(np.array(f([1, 2, 3])).ravel().tolist())
"""


@pytest.mark.parametrize("damage", ["truncated", "empty"])
def test_a_damaged_library_is_rebuilt_and_the_run_succeeds(tmp_path, damage):
    """A library cut short (a full disk, a killed copy) or emptied is never loaded (dlopen of a
    truncated library dies of SIGBUS, which is why this runs in a subprocess: a crash fails the
    test instead of killing pytest): the next run warns, rebuilds it and succeeds, and the run
    after that uses it silently."""
    env = {**os.environ, cache.ENV: str(tmp_path / "cache")}

    def run():
        return subprocess.run([sys.executable, "-c", _RUN_CUBE], env=env, capture_output=True,
                              text=True, timeout=120)

    first = run()
    assert first.returncode == 0, first.stderr
    (lib,) = _libraries(tmp_path / "cache")
    size = lib.stat().st_size
    os.truncate(lib, size // 3 if damage == "truncated" else 0)
    second = run()
    assert second.returncode == 0, (second.returncode, second.stderr)
    assert second.stdout == first.stdout == "[2.0, 9.0, 28.0]\n"
    assert "does not match the digest recorded when it was compiled" in second.stderr
    assert lib.stat().st_size == size
    third = run()
    assert third.returncode == 0 and "Warning" not in third.stderr, third.stderr


# ----------------------------------------------------------------------------------------------
# the directory


@pytest.mark.parametrize("mode", [0o777, 0o770, 0o757])
def test_a_cache_writable_by_others_is_refused_with_a_private_fallback(private, mode):
    private.mkdir(mode=0o700)
    os.chmod(private, mode)
    with pytest.warns(RuntimeWarning, match=f"writable by group or others .mode {mode:04o}"):
        d = cache.cache_dir()
    assert d == Path(tempfile.gettempdir(), f"vifs_sym-{os.geteuid()}").resolve()
    assert cache.problem(d) is None and stat.S_IMODE(d.stat().st_mode) == 0o700
    assert _compiled(cache.compile_function(_cube()))
    assert list(private.iterdir()) == []  # nothing written into the refused directory


def test_a_cache_below_a_directory_others_can_write_is_refused(private, tmp_path, monkeypatch):
    """Whoever can write a parent can rename the cache away and put their own in its place,
    unless the parent is sticky (as /tmp is)."""
    for sticky, refused in ((False, True), (True, False)):
        parent = tmp_path / f"shared{int(sticky)}"
        parent.mkdir()
        os.chmod(parent, 0o1777 if sticky else 0o777)
        monkeypatch.setenv(cache.ENV, str(parent / "cache"))
        why = cache.problem(parent / "cache")
        assert (why is not None) == refused, why
        if refused:
            assert "without the sticky bit" in why


def test_the_fallback_is_not_taken_through_a_symlink(private, tmp_path):
    """`vifs_sym-<uid>` in the shared temporary directory is a predictable name: a symlink put
    there (to a directory of ours) is not followed; a directory of this process is used."""
    private.mkdir(mode=0o700)
    os.chmod(private, 0o777)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir(mode=0o700)
    os.symlink(elsewhere, Path(tempfile.gettempdir(), f"vifs_sym-{os.geteuid()}"))
    with pytest.warns(RuntimeWarning, match="writable by group or others"):
        d = cache.cache_dir()
    assert d.parent == Path(tempfile.gettempdir()).resolve() and d.name.startswith("vifs_sym-")
    assert d != elsewhere and not d.is_symlink() and cache.problem(d) is None
    assert _compiled(cache.compile_function(_cube()))
    assert list(elsewhere.iterdir()) == []


def test_build_directories_left_by_a_killed_process_are_removed(private):
    """A build directory that only a killed process (SIGKILL) can leave is removed by the next
    compile of that Function once it is an hour old; a recent one may be a compile running in
    another process, and is left alone."""
    cache.compile_function(_cube())
    (lib,) = _libraries(private)
    lib.unlink()
    old, recent = private / ".vifs_test_cube-old.tmp", private / ".vifs_test_cube-new.tmp"
    for d in (old, recent):
        d.mkdir()
        (d / "vifs_test_cube.c").write_text("/* half */")
    hour_ago = time.time() - cache.STALE_BUILD_S - 60
    os.utime(old, (hour_ago, hour_ago))
    assert _compiled(cache.compile_function(_cube()))
    assert not old.exists() and recent.exists()


@pytest.mark.skipif(os.geteuid() != 0, reason="making a directory another user owns needs root")
def test_a_cache_owned_by_another_user_is_refused(private):
    private.mkdir(mode=0o700)
    os.chown(private, 65534, 65534)
    assert "not by this user" in cache.problem(private)
    with pytest.warns(RuntimeWarning, match="not by this user"):
        assert cache.cache_dir() != private


def test_under_umask_000_the_cache_is_private(private, monkeypatch):
    """The directories created (and the parents made for them), the library and its digest:
    none writable by group or others whatever the umask."""
    deep = private / "a" / "b"
    monkeypatch.setenv(cache.ENV, str(deep))
    old = os.umask(0)
    try:
        f = cache.compile_function(_cube())
    finally:
        os.umask(old)
    assert _compiled(f)
    for p in (private, private / "a", deep, *deep.iterdir()):
        assert stat.S_IMODE(p.stat().st_mode) & 0o077 == 0, (p, oct(p.stat().st_mode))


def test_an_empty_cache_variable_is_unset_not_the_current_directory(tmp_path, monkeypatch):
    """VIFS_CACHE_DIR="" means the default (as the XDG variables do), never ".": the current
    directory may be anyone's."""
    monkeypatch.setenv(cache.ENV, "")
    monkeypatch.delenv("XDG_CACHE_HOME", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    monkeypatch.chdir(tmp_path)
    assert cache.configured_dir() == tmp_path / "home" / ".cache" / "vifs_sym"
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache.configured_dir() == tmp_path / "xdg" / "vifs_sym"
    monkeypatch.setenv("XDG_CACHE_HOME", "relative")  # invalid for XDG: ignored
    assert cache.configured_dir() == tmp_path / "home" / ".cache" / "vifs_sym"


# ----------------------------------------------------------------------------------------------
# SIGTERM


@pytest.mark.parametrize("name", ["SIGTERM", "SIGHUP"])
def test_a_signal_mid_write_removes_the_temporary_file(tmp_path, name):
    """Under the CLI's handlers a SIGTERM or SIGHUP raises Terminated where the program is, so
    the atomic writer removes its temporary file (the signal's default action would leave it);
    the handlers before main() are restored after."""
    sig = getattr(signal, name)
    before = signal.signal(sig, signal.SIG_DFL)  # as in a shell (a test runner may ignore it)
    try:
        with cli._signals_as_interrupts() as signalled:
            with pytest.raises(cli.Terminated) as e:
                with atomic_open(tmp_path / "out.json", "w") as f:
                    f.write("{")
                    os.kill(os.getpid(), sig)
                    time.sleep(5)  # not reached: the handler raises first
        assert e.value.signum == sig and signalled == [sig]
        assert list(tmp_path.iterdir()) == []
        assert signal.getsignal(sig) == signal.SIG_DFL
    finally:
        signal.signal(sig, before)


def _slow_compiler(tmp_path: Path) -> tuple[Path, Path]:
    """A CC that records its pid, leaves a temporary file where a compiler would ($TMPDIR)
    and takes a minute: a compile that is surely running when the signal comes."""
    pidfile = tmp_path / "cc.pid"
    cc = tmp_path / "slowcc"
    cc.write_text(textwrap.dedent(f"""\
        #!/bin/sh
        : > "$TMPDIR/ccTEMP.o"
        echo $$ > "{pidfile}"
        sleep 60
        exec {cache.compiler()} "$@"
        """))
    cc.chmod(0o755)
    return cc, pidfile


def _gone(pid: int) -> bool:
    """No process `pid` runs (a zombie waiting for a reaper does not run)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    try:
        return Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()[0] == "Z"
    except OSError:
        return True


def _started(pidfile: Path, proc: subprocess.Popen) -> int:
    """The slow compiler's pid, once it runs (the process compiling must not end before)."""
    deadline = time.monotonic() + 120
    while not pidfile.exists() or not pidfile.read_text().strip():
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "the compile never started"
        time.sleep(0.02)
    return int(pidfile.read_text())


@pytest.mark.parametrize("name, code, line", [
    ("SIGTERM", 143, "vifs: terminated (SIGTERM)"), ("SIGINT", 130, "vifs: interrupted")])
def test_a_signal_during_a_compile_leaves_no_temporary_files(tmp_path, name, code, line):
    """`vifs simulate --out` with an empty cache, stopped by SIGTERM or SIGINT while it
    compiles: exit 143 or 130 with one line, the compiler killed, no temporary directory in
    the cache and nothing in the output directory."""
    cc, pidfile = _slow_compiler(tmp_path)
    cache_d, out = tmp_path / "cache", tmp_path / "out"
    env = {**os.environ, cache.ENV: str(cache_d), "CC": str(cc), "MPLBACKEND": "Agg"}
    proc = subprocess.Popen([sys.executable, "-m", "analysis.cli", "simulate", "--beats", "2",
                             "--out", str(out)], cwd=REPO, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        compiler = _started(pidfile, proc)
        assert [p.name for p in cache_d.iterdir() if p.name.endswith(".tmp")]  # compiling
        proc.send_signal(getattr(signal, name))
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == code, stderr
    assert stderr.strip().splitlines()[-1] == line
    assert _gone(compiler)  # the compiler (its whole group) was killed
    assert list(cache_d.iterdir()) == []
    assert not out.exists() or list(out.iterdir()) == []


_COMPILE_IN_A_THREAD = """
import threading
import casadi as ca
from vifs_sym import cache
x = ca.SX.sym("x", 3)
# as a study's worker compiles: in a thread of a process its parent may kill at any time
threading.Thread(target=cache.compile_function,
                 args=(ca.Function("vifs_test_cube", [x], [x**3 + 1]),)).run()
"""


def _compiling_in_a_child(tmp_path: Path):
    """(process, compiler pid, cache directory): a child process compiling as a study's worker
    does, with the slow compiler surely running and its build directory in the cache."""
    cc, pidfile = _slow_compiler(tmp_path)
    cache_d = tmp_path / "cache"
    env = {**os.environ, cache.ENV: str(cache_d), "CC": str(cc)}
    proc = subprocess.Popen([sys.executable, "-c", _COMPILE_IN_A_THREAD], cwd=REPO, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        compiler = _started(pidfile, proc)
        assert [p.name for p in cache_d.iterdir() if p.name.endswith(".tmp")]  # compiling
    except BaseException:
        proc.kill()
        raise
    return proc, compiler, cache_d


def test_a_compile_whose_process_is_killed_leaves_no_compiler_and_no_build_directory(tmp_path):
    """The process compiling is killed by SIGKILL (as a study's parent kills a worker: nothing
    of it runs after): its compiler's supervisor kills the compiler's group and removes the
    build directory. Before, the compiler ran on and the directory stayed for an hour."""
    proc, compiler, cache_d = _compiling_in_a_child(tmp_path)
    try:
        proc.kill()
        proc.communicate(timeout=60)
        deadline = time.monotonic() + 30  # the supervisor looks for its parent 20 times a s
        while (not _gone(compiler) or list(cache_d.iterdir())) and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        proc.kill()
    assert _gone(compiler), "the compiler outlived the process that started it"
    assert list(cache_d.iterdir()) == []


def test_a_stopped_studys_worker_leaves_no_compiler_and_no_build_directory(tmp_path):
    """A study stopped while a worker compiles (analysis.study): the worker is suspended, what
    it started is ended, then the worker is killed. The compiler's supervisor, sent SIGTERM,
    kills its compiler and removes the build directory before it exits, so nothing is left
    when the worker dies (SIGKILL to every descendant left the directory for an hour)."""
    import psutil

    from analysis.study import _stop_children

    proc, compiler, cache_d = _compiling_in_a_child(tmp_path)
    try:
        worker = psutil.Process(proc.pid)
        worker.suspend()
        _stop_children(worker)
        worker.kill()
        proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert _gone(compiler), "the compiler outlived the stopped worker"
    assert list(cache_d.iterdir()) == []


_KILLED_MID_WRITE = """
import contextlib, os, signal, sys, time
from analysis import cli, io
real = io.atomic_open
@contextlib.contextmanager
def killed_mid_write(path, mode="wb"):
    with real(path, mode) as f:
        yield f
        f.flush()  # the first output file is written to its temporary name, not renamed
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(30)  # not reached: the handler raises first
io.atomic_open = killed_mid_write
sys.exit(cli.main(sys.argv[1:]))
"""


def test_sigterm_while_writing_outputs_leaves_no_temporary_files(tmp_path):
    """The same run stopped while it writes its first output file (the signal sent from inside
    the write, so it always lands there): exit 143, no `.NAME.PID.HEX.tmp` and no half file."""
    out = tmp_path / "out"
    env = {**os.environ, cache.ENV: str(tmp_path / "cache"), "MPLBACKEND": "Agg"}
    proc = subprocess.run([sys.executable, "-c", _KILLED_MID_WRITE, "simulate", "--beats", "2",
                           "--out", str(out)], cwd=REPO, env=env, capture_output=True, text=True,
                          timeout=180)
    assert proc.returncode == 143, proc.stderr
    assert proc.stderr.strip().splitlines()[-1] == "vifs: terminated (SIGTERM)"
    assert list(out.iterdir()) == []
    assert not [p for p in (tmp_path / "cache").iterdir() if p.name.endswith(".tmp")]


# --- memos ------------------------------------------------------------------------------------


def _memo(private, parts, sources=(), calls=None):
    calls = [] if calls is None else calls

    def make():
        calls.append(1)
        return {"value": np.arange(4.0) * len(calls), "parts": parts}

    return cache.memoized("vifs_test_memo", parts, make, sources=sources), calls


def test_a_memo_is_made_once_and_kept_private(private, tmp_path):
    calls = []
    a, _ = _memo(private, ("x", 1), calls=calls)
    b, _ = _memo(private, ("x", 1), calls=calls)
    assert len(calls) == 1 and np.array_equal(a["value"], b["value"])
    (memo,) = (tmp_path / "cache").glob("vifs_test_memo-*.pkl")
    assert stat.S_IMODE(memo.stat().st_mode) == 0o600
    assert cache._recorded_digest(memo) is not None
    c, _ = _memo(private, ("x", 2), calls=calls)  # other inputs: another memo
    assert len(calls) == 2 and c["parts"] == ("x", 2)


def test_a_memo_of_other_code_is_not_taken(private, tmp_path):
    src = tmp_path / "src"
    src.mkdir()
    (src / "m.py").write_text("A = 1\n")
    calls = []
    _memo(private, "p", sources=(src,), calls=calls)
    cache._source_digest.cache_clear()
    (src / "m.py").write_text("A = 2\n")
    _memo(private, "p", sources=(src,), calls=calls)
    cache._source_digest.cache_clear()
    assert len(calls) == 2


def test_an_altered_memo_is_not_loaded_but_made_again(private, tmp_path):
    """A pickle runs code as it loads: one whose bytes are not those recorded is never
    unpickled (a planted one that would write a marker file does not run)."""
    calls = []
    _memo(private, "q", calls=calls)
    (memo,) = (tmp_path / "cache").glob("vifs_test_memo-*.pkl")
    marker = tmp_path / "ran"

    class Planted:
        def __reduce__(self):
            return (Path.touch, (marker,))

    import pickle

    memo.write_bytes(pickle.dumps(Planted()))
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        out, _ = _memo(private, "q", calls=calls)
    assert not marker.exists() and len(calls) == 2 and out["parts"] == "q"
    assert any("not loading the cached memo" in str(x.message) for x in w)


def test_an_unpicklable_result_is_returned_not_kept_and_says_so_once(private, tmp_path):
    """A result that does not pickle (here a local closure, what the design once held) is
    returned, not kept: one warning naming the memo and the reason for the process however
    often it is made, and memo_status says so (the JSON of vifs fly carries it)."""
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        for _ in range(2):
            out = cache.memoized("vifs_test_memo", "r", lambda: (lambda: 3))
            assert out() == 3
    assert not list((tmp_path / "cache").glob("vifs_test_memo-*"))
    (warning,) = [str(x.message) for x in w]
    assert "vifs_test_memo memo is not kept" in warning and "pickle" in warning
    status = cache.memo_status("vifs_test_memo")
    assert status.startswith("not kept: ") and "pickle" in status


def test_a_memo_of_the_wrong_type_is_made_again(private, tmp_path):
    """A memo that verifies but holds another type than the caller expects (another version's
    result under the same key, a planted one with its digest) is not returned: one warning,
    made again, and the right one kept."""
    cache.memoized("vifs_test_memo", "t", lambda: [1, 2, 3])
    with pytest.warns(RuntimeWarning, match="it holds a list, expected a dict"):
        out = cache.memoized("vifs_test_memo", "t", lambda: {"a": 1}, expected=dict)
    assert out == {"a": 1} and cache.memo_status("vifs_test_memo") == "written"
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert cache.memoized("vifs_test_memo", "t", _never_called, expected=dict) == {"a": 1}
    assert cache.memo_status("vifs_test_memo") == "loaded"


def _never_called():
    raise AssertionError("made again: the memo was not loaded")


# --- a FIFO or a directory where a library, a memo or a digest should be ----------------------


@pytest.fixture
def no_fifo_opened(monkeypatch):
    """os.open of a FIFO fails the test at once (it would wait for a writer forever)."""
    real = os.open

    def guarded(path, *args, **kwargs):
        st = os.stat(path) if os.path.exists(path) else None  # stat of a FIFO never blocks
        assert st is None or not stat.S_ISFIFO(st.st_mode), f"a FIFO was opened: {path}"
        return real(path, *args, **kwargs)

    monkeypatch.setattr(os, "open", guarded)


def _plant(path: Path, kind: str) -> None:
    path.unlink()
    if kind == "fifo":
        os.mkfifo(path, 0o600)
    else:
        path.mkdir(mode=0o700)
        (path / "inside").write_text("x")


@pytest.mark.parametrize("kind", ["fifo", "directory"])
@pytest.mark.parametrize("where", ["library", "digest"])
def test_a_fifo_or_directory_for_a_library_is_rebuilt(private, no_fifo_opened, kind, where):
    """A FIFO or a directory at a library's name or its digest's: never opened (a FIFO's open
    blocks forever), one warning, the library rebuilt under its own name and loaded."""
    cache.compile_function(_cube())
    (lib,) = _libraries(private)
    side = lib.with_name(lib.name + ".sha256")
    _plant(lib if where == "library" else side, kind)
    with pytest.warns(RuntimeWarning, match="not loading the cached library.*not a regular"):
        f = cache.compile_function(_cube())
    assert _compiled(f) and np.allclose(np.array(f([1, 2, 3])).ravel(), [2, 9, 28])
    assert stat.S_ISREG(os.lstat(lib).st_mode) and stat.S_ISREG(os.lstat(side).st_mode)
    assert cache.verified(lib)
    assert sorted(p.name for p in private.iterdir()) == [lib.name, side.name]


@pytest.mark.parametrize("kind", ["fifo", "directory"])
@pytest.mark.parametrize("where", ["memo", "digest"])
def test_a_fifo_or_directory_for_a_memo_is_made_again(private, no_fifo_opened, kind, where):
    calls = []
    _memo(private, "f", calls=calls)
    (memo,) = private.glob("vifs_test_memo-*.pkl")
    _plant(memo if where == "memo" else memo.with_name(memo.name + ".sha256"), kind)
    with pytest.warns(RuntimeWarning, match="not loading the cached memo.*not a regular"):
        out, _ = _memo(private, "f", calls=calls)
    assert len(calls) == 2 and out["parts"] == "f"
    assert cache.memo_status("vifs_test_memo") == "written" and cache.verified(memo)
    _memo(private, "f", calls=calls)
    assert len(calls) == 2 and cache.memo_status("vifs_test_memo") == "loaded"


# --- the loop's design ------------------------------------------------------------------------


def test_the_fly_loops_design_is_written_once_then_loaded(private, monkeypatch):
    """The design of `vifs fly`'s loop (the default vehicle, its onboard sensors) in an empty
    cache is made and written; the next design of the same loop loads it, making nothing.
    Fails where the design does not pickle (a local closure in the model did that, and the
    memo was silently never written)."""
    from analysis.closed_loop import ONBOARD_SENSORS, make_sensors
    from ocp import design
    from vifs_sym import Insect

    made = []
    real = design._exact_design
    monkeypatch.setattr(design, "_exact_design", lambda *a: made.append(a) or real(*a))
    insect = Insect.load(cli.DEFAULT_SPECIES)
    first = design.design_model(insect, make_sensors(ONBOARD_SENSORS))
    assert cache.memo_status("design") == "written" and len(made) == 1
    (memo,) = private.glob("design-*.pkl")
    assert cache.verified(memo)
    second = design.design_model(insect, make_sensors(ONBOARD_SENSORS))
    assert cache.memo_status("design") == "loaded" and len(made) == 1
    assert second.states == first.states and second.measured == first.measured
    for name in ("Phi", "Gamma", "C", "D", "y0", "x_orbit"):
        np.testing.assert_array_equal(getattr(second, name), getattr(first, name))


def test_a_second_vifs_fly_loads_the_design_and_says_so(capsys, monkeypatch):
    """Two `vifs fly --json` runs (in the user's cache, where the libraries are): the second
    loads the design memo, makes no design, and its JSON says "design_memo": "loaded"."""
    from ocp import design

    made = []
    real = design._exact_design
    monkeypatch.setattr(design, "_exact_design", lambda *a: made.append(a) or real(*a))
    records = []
    for _ in range(2):
        code = cli.main(["fly", "--duration", "0.02", "--json"])
        out, err = capsys.readouterr()
        assert code == 0, err
        records.append(json.loads(out))
    assert records[0]["design_memo"] in ("written", "loaded")
    assert records[1]["design_memo"] == "loaded" and len(made) <= 1
