"""The compiled-code cache: C code generation, compile, and a library loaded only if it is ours.

Loading a shared library runs its code (its constructors run inside dlopen), so a library is
loaded from the cache only where nobody else could have put it there and only if it is the file
this process's user compiled:

- The directory is `$VIFS_CACHE_DIR`, else `$XDG_CACHE_HOME/vifs_sym`, else
  `~/.cache/vifs_sym`. An empty VIFS_CACHE_DIR counts as unset (as the XDG specification says of
  its own variables): taken literally it would mean the current directory, a place others may
  write. Missing directories are created 0700 whatever the umask.
- It is refused, with one warning per process, where it is not owned by the user, is writable by
  group or others, or sits below a directory that someone else could rename it out of (one
  writable by group or others without the sticky bit, or owned by another user: /tmp itself is
  fine). Compiled code then goes to a private fallback, `vifs_sym-<uid>` in the temporary
  directory (checked the same way), else a directory of this process removed at exit, else
  nowhere (CasADi's virtual machine). The fallback's predictable name is taken only as a real
  directory, never through a symlink.
- A library is compiled in a private temporary directory inside the cache (its source, the
  compiler's own temporary files and its output), made 0700, then its sha256 is written beside
  it (`NAME.so.sha256`, 0600, in `sha256sum` format), and both are renamed into place: a
  half-written library never has the final name. The compiler runs under a supervisor process
  in a session of its own: an interrupt (KeyboardInterrupt, or SIGTERM as the CLI raises it)
  kills the compiler's process group and removes the directory, and where the process that
  started the compile dies without a word (a study's worker killed by its parent) the
  supervisor kills the group and removes the directory itself. One that only a power cut could
  leave is removed by a later compile once it is an hour old.
- Nothing at a library's, a digest's or a memo's name is opened unless it is a regular file (a
  FIFO would block the open forever); anything else there (a FIFO, a directory) is not
  verified, warned about once and replaced by the rebuilt file.
- Before the library is loaded, the recorded digest is checked against the file (both regular
  files owned by the user, not writable by group or others): a truncated, replaced or planted
  library is never loaded (dlopen of a truncated one is a SIGBUS), it is rebuilt. A library that
  passes and still fails to load is rebuilt once; after that, or where no compiler works, the
  Function runs in CasADi's virtual machine (one warning; the same numbers, slower).

What this does not defend against: the user's own account (a process of the same user can write
a library and its digest alike) and root.
"""

from __future__ import annotations

import atexit
import functools
import hashlib
import os
import shutil
import stat
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path

import casadi as ca

ENV = "VIFS_CACHE_DIR"
# Part of every library's key: a change in how libraries are built or recorded makes a new
# name, so an old library is never taken for a new one (and libraries of versions that wrote
# no digest are ignored, not warned about).
_FORMAT = "vifs_sym-cache-2"

_warned: set[str] = set()  # warnings given once per process (by their text)
_warned_no_compiler = False
_process_dir: Path | None = None  # the last-resort fallback, created once, removed at exit


def _warn_once(message: str) -> None:
    if message not in _warned:
        _warned.add(message)
        warnings.warn(message, RuntimeWarning, stacklevel=3)


# ----------------------------------------------------------------------------------------------
# The directory


def configured_dir() -> Path:
    """The cache directory asked for by the environment, before any check (absolute)."""
    value = os.environ.get(ENV, "")
    if value:
        return Path(value).expanduser().absolute()
    xdg = os.environ.get("XDG_CACHE_HOME", "")
    # XDG: a relative XDG_CACHE_HOME is invalid and ignored
    base = Path(xdg) if os.path.isabs(xdg) else Path.home() / ".cache"
    return base / "vifs_sym"


def _make_private(path: Path) -> None:
    """mkdir -p, each directory created here 0700 whatever the umask (XDG asks 0700 of the
    directories it creates; a 0777 ~/.cache would make the cache below it unsafe)."""
    missing = []
    p = path
    while not os.path.lexists(p):
        missing.append(p)
        p = p.parent
    for d in reversed(missing):
        try:
            os.mkdir(d, 0o700)
        except FileExistsError:  # another process made it: it is checked below like any other
            continue
        os.chmod(d, 0o700)  # mkdir's mode is masked by the umask, and a umask can remove r/x


def problem(path: Path) -> str | None:
    """Why `path` must not hold compiled code for this user (None: it may), creating it
    (0700) where it is missing."""
    uid = os.geteuid()
    try:
        _make_private(path)
        real = Path(os.path.realpath(path))
        st = os.stat(real)
    except OSError as e:
        return f"it cannot be used ({e.strerror or e})"
    if not stat.S_ISDIR(st.st_mode):
        return "it is not a directory"
    if st.st_uid != uid:
        return f"it is owned by uid {st.st_uid}, not by this user (uid {uid})"
    if st.st_mode & 0o022:
        return f"it is writable by group or others (mode {stat.S_IMODE(st.st_mode):04o})"
    for parent in real.parents:  # whoever can rename an entry of a parent can swap the cache
        try:
            pst = os.lstat(parent)
        except OSError as e:
            return f"its parent {parent} cannot be checked ({e.strerror})"
        if pst.st_uid not in (0, uid):
            return f"its parent {parent} is owned by uid {pst.st_uid}"
        if pst.st_mode & 0o022 and not pst.st_mode & stat.S_ISVTX:
            return (f"its parent {parent} is writable by group or others without the sticky "
                    f"bit (mode {stat.S_IMODE(pst.st_mode):04o})")
    return None


def cache_dir() -> Path:
    """The directory compiled libraries are kept in: the configured one where it is private to
    this user, else (with one warning) a private fallback. OSError where none is private."""
    global _process_dir
    try:
        wanted = configured_dir()
    except RuntimeError as e:  # Path.home(): no HOME and no passwd entry
        wanted, why = None, f"no home directory ({e})"
    else:
        why = problem(wanted)
        if why is None:
            return Path(os.path.realpath(wanted))
    user_tmp = Path(tempfile.gettempdir()) / f"vifs_sym-{os.geteuid()}"
    # a predictable name in a shared directory: a symlink there is someone else's choice of
    # where our libraries go, so only a real directory is taken
    fallback = (user_tmp if not user_tmp.is_symlink() and problem(user_tmp) is None
                else None)
    if fallback is None:
        if _process_dir is None or problem(_process_dir) is not None:
            _process_dir = Path(tempfile.mkdtemp(prefix="vifs_sym-"))  # 0700, a new name
            atexit.register(shutil.rmtree, _process_dir, ignore_errors=True)
        if problem(_process_dir) is None:
            fallback = _process_dir
    where = "the cache directory" if wanted is None else f"the cache directory {wanted}"
    if fallback is None:
        raise OSError(f"{where} is not safe ({why}) and no private directory can be made in "
                      f"{tempfile.gettempdir()}")
    _warn_once(f"vifs_sym: not using {where} for compiled code: {why}, so a library there "
               f"could be someone else's; using {fallback} instead (set {ENV} to a directory "
               "only you can write)")
    return Path(os.path.realpath(fallback))


# ----------------------------------------------------------------------------------------------
# One library


def _sidecar(library: Path) -> Path:
    return library.with_name(library.name + ".sha256")


def _read_private(path: Path, limit: int = -1) -> bytes | None:
    """The content of `path` (at most `limit` bytes) if it is a regular file owned by this
    user and not writable by group or others, checked on the open file (opened without
    following a symlink, so what is checked is what is read); None otherwise. Nothing but a
    regular file is opened (a FIFO's open would wait for a writer, forever): lstat first, and
    O_NONBLOCK for one swapped in between, which then fails the check on the open file."""
    flags = (os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_NOFOLLOW", 0)
             | getattr(os, "O_CLOEXEC", 0))
    try:
        if not stat.S_ISREG(os.lstat(path).st_mode):
            return None
        fd = os.open(path, flags)
    except OSError:
        return None
    with os.fdopen(fd, "rb") as f:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode) or st.st_uid != os.geteuid() or st.st_mode & 0o022:
            return None
        return f.read(limit)


def _private_file_digest(path: Path) -> str | None:
    """sha256 of a private regular file of this user (_read_private); None otherwise."""
    data = _read_private(path)  # a library is at most a few MB
    return None if data is None else hashlib.sha256(data).hexdigest()


def _is_regular(path: Path) -> bool:
    """A regular file (not a symlink) or nothing there."""
    try:
        return stat.S_ISREG(os.lstat(path).st_mode)
    except FileNotFoundError:
        return True
    except OSError:
        return False


def _recorded_digest(library: Path) -> str | None:
    """The digest recorded beside `library` when it was compiled; None if there is none, or the
    record is not a private file of this user in the expected form."""
    data = _read_private(_sidecar(library), limit=200)
    if data is None:
        return None
    text = data.decode("ascii", "replace").split()
    if len(text) != 2 or text[1] != library.name or len(text[0]) != 64:
        return None
    return text[0].lower()


def verified(library: Path, what: str = "library") -> bool:
    """Whether `library` is the file compiled (or written: a memo) by this user: its sha256
    matches the one recorded beside it. Reads the file; never loads it. A file that is there
    but fails gives one warning (it is rebuilt); a missing one is just missing."""
    if not os.path.lexists(library):
        return False
    recorded = _recorded_digest(library)
    actual = _private_file_digest(library)
    if recorded is not None and actual == recorded:
        return True
    if not all(_is_regular(p) for p in (library, _sidecar(library))):
        why = "it or its digest record is not a regular file (a FIFO, a directory, a symlink)"
    elif recorded is None:
        why = "no digest was recorded for it (it was not compiled here)"
    elif actual is None:
        why = "it is not a private regular file of this user"
    else:
        why = "it does not match the digest recorded when it was compiled (truncated or altered)"
    _warn_once(f"vifs_sym: not loading the cached {what} {library}: {why}; rebuilding it")
    return False


# The compiler's supervisor, a Python process of its own (argv: the pid that started it, the
# build directory, the command). It runs the compiler in a process group of its own and kills
# that group (cc1, as, ld too) when told to (SIGTERM) or when the process that started it is
# gone however it died (a study's worker killed by its parent, SIGKILL included: nothing of
# that process runs then), removing the build directory in either case (after a SIGTERM the
# caller removes it too, but a stopped study kills its workers right after their compilers).
_SUPERVISOR = r"""
import os, shutil, signal, sys, time
parent, build, command = int(sys.argv[1]), sys.argv[2], sys.argv[3:]
child = None
def kill_group():
    try:
        os.killpg(child, signal.SIGKILL)
    except OSError:  # the group has ended
        pass
    try:
        os.waitpid(child, 0)
    except ChildProcessError:  # reaped already
        pass
def remove_build():
    for _ in range(5):
        shutil.rmtree(build, ignore_errors=True)
        if not os.path.lexists(build):
            break
        time.sleep(0.02)
def stop(*_):
    if child is not None:
        kill_group()
    remove_build()  # the caller would too, but it may be killed next (a stopped study's worker)
    os._exit(128 + signal.SIGTERM)
signal.signal(signal.SIGTERM, stop)
signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGTERM})  # no stop() before the group exists
child = os.fork()
if child == 0:
    os.setpgid(0, 0)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGTERM})
    try:
        os.execvp(command[0], command)
    except OSError as e:
        os.write(2, f"{command[0]}: {e.strerror}\n".encode())
    os._exit(127)
try:
    os.setpgid(child, child)
except OSError:  # the child has exec'd: it set its group itself first
    pass
signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGTERM})
while True:
    pid, status = os.waitpid(child, os.WNOHANG)
    if pid:
        code = os.waitstatus_to_exitcode(status)
        os._exit(code if code >= 0 else 128 - code)
    if os.getppid() != parent:
        signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGTERM})
        kill_group()
        remove_build()
        os._exit(1)
    time.sleep(0.05)
"""


def _run_compiler(command: list[str], cwd: Path) -> None:
    """Run the compiler under its supervisor (_SUPERVISOR) in a session of its own, with its
    temporary files in `cwd`. On any exception here (KeyboardInterrupt, the CLI's Terminated)
    the supervisor is told to kill the compiler's group and waited for, so nothing keeps
    writing after the caller removes `cwd`; where this process dies without a word, the
    supervisor kills the group and removes `cwd` itself."""
    env = {**os.environ, "TMPDIR": str(cwd), "TMP": str(cwd), "TEMP": str(cwd)}
    supervised = [sys.executable, "-I", "-S", "-c", _SUPERVISOR, str(os.getpid()), str(cwd),
                  *command]
    proc = subprocess.Popen(supervised, cwd=cwd, env=env, stdin=subprocess.DEVNULL,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            errors="replace", start_new_session=True)
    try:
        out, err = proc.communicate()
    except BaseException:
        proc.terminate()
        proc.wait()
        raise
    if proc.returncode:
        raise subprocess.CalledProcessError(proc.returncode, command, out, err)


def _remove_tree(path: Path) -> None:
    """rm -r, again after a moment where a killed compiler's last write raced the first try."""
    for _ in range(5):
        shutil.rmtree(path, ignore_errors=True)
        if not os.path.lexists(path):
            return
        time.sleep(0.02)


# A build directory older than this is one a killed process (SIGKILL, a power cut) left: no
# compile takes an hour, so removing it cannot disturb one still running.
STALE_BUILD_S = 3600.0


def _remove_stale_builds(directory: Path, name: str) -> None:
    for old in directory.glob(f".{name}-*.tmp"):
        try:
            st = old.lstat()
            if stat.S_ISDIR(st.st_mode) and time.time() - st.st_mtime > STALE_BUILD_S:
                _remove_tree(old)
        except OSError:
            pass


def build(command: list[str], source: str, name: str, library: Path) -> None:
    """Compile `source` into `library` and record its digest: compiled in a private temporary
    directory next to it, then the digest and the library renamed into place (the digest
    first: a library is never in place without its record)."""
    _remove_stale_builds(library.parent, name)
    tmp = None
    try:
        tmp = Path(tempfile.mkdtemp(prefix=f".{name}-", suffix=".tmp", dir=library.parent))
        (tmp / f"{name}.c").write_text(source)
        # relative names: the library does not depend on the temporary directory's name, so
        # concurrent compiles of one key write the same bytes
        _run_compiler([*command, f"{name}.c", "-o", f"{name}.so", "-lm"], cwd=tmp)
        so = tmp / f"{name}.so"
        os.chmod(so, 0o700)  # the compiler's mode follows the umask (0777 under umask 000)
        _record_and_place(so, library, tmp)
    finally:
        if tmp is not None:
            _remove_tree(tmp)


def _record_and_place(made: Path, target: Path, tmp: Path) -> None:
    """Record the digest of `made` (a private file in the private directory `tmp`) beside
    `target`, then rename `made` onto it: the digest first, so a file is never in place
    without its record."""
    digest = _private_file_digest(made)
    if digest is None:
        raise OSError(f"{made} is not a private regular file")
    record = tmp / "digest"
    fd = os.open(record, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as f:
        os.fchmod(f.fileno(), 0o600)
        f.write(f"{digest}  {target.name}\n")
        f.flush()
        os.fsync(f.fileno())
    with open(made, "rb") as f:
        os.fsync(f.fileno())
    for final in (_sidecar(target), target):  # a directory there cannot be renamed over
        _displace_directory(final, tmp)
    os.replace(record, _sidecar(target))
    os.replace(made, target)


def _displace_directory(path: Path, tmp: Path) -> None:
    """Move a directory standing at `path` (in the private cache: only this user can have put
    it there) into the build directory `tmp`, removed with it; rename replaces anything
    else (a FIFO, a symlink) itself."""
    try:
        if stat.S_ISDIR(os.lstat(path).st_mode):
            os.replace(path, tempfile.mkdtemp(prefix="displaced-", dir=tmp))
    except FileNotFoundError:
        pass


# ----------------------------------------------------------------------------------------------
# Memos: results too costly to recompute in every process, kept as pickles


@functools.cache
def _source_digest(directories: tuple[str, ...]) -> str:
    """sha256 over the Python sources under the directories (names and bytes): a memo made by
    other code is never taken for this code's."""
    h = hashlib.sha256()
    for d in directories:
        for f in sorted(Path(d).rglob("*.py")):
            h.update(str(f.relative_to(d)).encode())
            h.update(f.read_bytes())
    return h.hexdigest()


# How the last memoized(name) of this process went, by name: "loaded", "written" or
# "not kept: <reason>" (memo_status).
_memo_status: dict[str, str] = {}


def memo_status(name: str) -> str | None:
    """How this process's last memoized(name) went: "loaded" (from the cache), "written" (made
    and kept), "not kept: <reason>" (made, and made again by every later process), or None
    (no such memo asked for). For a command's JSON record."""
    return _memo_status.get(name)


def _not_kept(name: str, why: str) -> None:
    _memo_status[name] = f"not kept: {why}"
    _warn_once(f"vifs_sym: the {name} memo is not kept ({why}); it is made again in every "
               "process")


def _why(e: BaseException) -> str:
    return f"{type(e).__name__}: {' '.join(str(e).split())}"[:200]


def memoized(name: str, parts, make, sources=(), expected: type | None = None):
    """make()'s result, made once per key and kept in the cache directory as a pickle. The key
    is the sha256 of `parts` pickled (the inputs: anything picklable), the Python sources under
    the `sources` directories (the code that computes it) and the versions of CasADi and NumPy.
    A pickle runs code as it loads, as a library does, so a memo is written and checked as the
    libraries are (module docstring): private, its digest beside it, loaded only if it is the
    file this user wrote and (`expected`) of the expected type. Anything else (no private
    directory, a file that fails the check, does not unpickle or is of another type, a result
    that does not pickle) recomputes, never fails, and says so once: a warning, and
    memo_status(name)."""
    import pickle

    import numpy as np

    try:
        key = hashlib.sha256(pickle.dumps(parts) + _source_digest(tuple(map(str, sources))
                                                                  ).encode()
                             + f"{ca.__version__} {np.__version__} {_FORMAT}".encode()
                             ).hexdigest()[:24]
        path = cache_dir() / f"{name}-{key}.pkl"
    except Exception as e:  # noqa: BLE001 - unpicklable inputs, no private directory
        _not_kept(name, f"no key or directory for it: {_why(e)}")
        return make()
    if verified(path, what="memo"):
        try:
            out = pickle.loads(_read_private(path))
        except Exception as e:  # noqa: BLE001 - an unreadable memo is only a slower start
            _warn_once(f"vifs_sym: not loading the cached memo {path}: it does not unpickle "
                       f"({_why(e)}); making it again")
        else:
            if expected is None or isinstance(out, expected):
                _memo_status[name] = "loaded"
                return out
            _warn_once(f"vifs_sym: not loading the cached memo {path}: it holds a "
                       f"{type(out).__name__}, expected a {expected.__name__}; making it again")
    out = make()
    try:
        _write_memo(path, pickle.dumps(out))
    except Exception as e:  # noqa: BLE001 - a result that does not pickle, a full disk
        _not_kept(name, _why(e))
    else:
        _memo_status[name] = "written"
    return out


def _write_memo(path: Path, data: bytes) -> None:
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.stem}-", suffix=".tmp", dir=path.parent))
    try:
        made = tmp / "memo"
        fd = os.open(made, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        _record_and_place(made, path, tmp)
    finally:
        _remove_tree(tmp)


# ----------------------------------------------------------------------------------------------
# Compile a Function


def compiler() -> str | None:
    return os.environ.get("CC") or shutil.which("gcc") or shutil.which("cc")


@functools.cache
def native_flags() -> tuple[str, ...]:
    """-O1 for this machine's CPU type, named (gcc's -march=native resolved: the cache keys a
    library by its command, so another CPU type gets its own), without contracting a * b + c
    into fused multiply-adds: the numbers are those of the plain -O1 build, bit for bit (the
    closed loop of ocp.nmpc's real-time iteration amplifies a change in the last bit tenfold a
    wingbeat). Its exact map's Jacobians ran in 0.59 ms instead of 0.75 (-O3 as -O1; measured
    on the shared machine, a rocketlake Xeon). Plain -O1 where the compiler cannot say (clang,
    no gcc). Asked once per process."""
    try:
        out = subprocess.run([compiler() or "cc", "-march=native", "-Q", "--help=target"],
                             capture_output=True, text=True, timeout=60).stdout
    except (OSError, subprocess.SubprocessError):
        return ("-O1",)
    arch = [line.split()[1] for line in out.splitlines()
            if line.split()[:1] == ["-march="] and len(line.split()) == 2]
    if not arch or not arch[0].replace("-", "").isalnum():
        return ("-O1",)
    return ("-O1", f"-march={arch[0]}", "-ffp-contract=off")


def _interpreted(fn: ca.Function, why: str) -> ca.Function:
    global _warned_no_compiler
    if not _warned_no_compiler:
        warnings.warn(f"vifs_sym: {why}; using CasADi's virtual machine instead (same results, "
                      "slower)", RuntimeWarning, stacklevel=3)
        _warned_no_compiler = True
    return fn


def compile_function(fn: ca.Function, flags: tuple[str, ...] = ("-O3",),
                     derivatives: bool = False) -> ca.Function:
    """fn as compiled C from the cache (compiled there first where needed); fn itself, with one
    warning, where no compiler works or no library can be loaded. derivatives: the library also
    holds fn's Jacobian (jac_<name>), its reverse derivative (adj1_<name>) and that one's
    Jacobian (jac_adj1_<name>), the names CasADi looks for in an external library: an NLP's
    constraint Jacobian and its Lagrangian's Hessian (reverse, then forward over it) then run
    compiled instead of differentiating the call in the virtual machine."""
    cc = compiler()
    name = fn.name()
    cg = ca.CodeGenerator(f"{name}.c", {"with_header": False})
    cg.add(fn)
    if derivatives:
        adjoint = fn.reverse(1)
        for d in (fn.jacobian(), adjoint, adjoint.jacobian()):
            cg.add(d)
    source = cg.dump()
    command = [cc or "cc", *flags, "-fPIC", "-shared"]
    key = hashlib.sha256(
        (source + " ".join(command) + ca.__version__ + _FORMAT).encode()).hexdigest()[:20]
    try:
        library = cache_dir() / f"{name}_{key}.so"
    except OSError as e:
        return _interpreted(fn, f"no private directory for compiled code ({e})")
    failure = None
    for attempt in range(2):  # a library that fails to load is rebuilt once
        if attempt or not verified(library):
            try:
                if cc is None:
                    raise FileNotFoundError("no C compiler found (set CC, or install gcc)")
                if len(source) > 100_000:  # seconds of gcc (-O3 ~50 kB/s, -O1 ~100): say so
                    print(f"vifs_sym: compiling {name} to C (once; about "
                          f"{len(source) / (1e5 if '-O1' in flags else 5e4):.0f} s)",
                          file=sys.stderr, flush=True)
                build(command, source, name, library)
            except (OSError, subprocess.CalledProcessError) as e:
                detail = (getattr(e, "stderr", "") or str(e)).strip()[:200]
                return _interpreted(fn, f"C compilation failed ({detail})")
        try:
            return ca.external(name, str(library))
        except RuntimeError as e:
            failure = e
    text = " ".join(str(failure).split())[:200]
    return _interpreted(fn, f"the compiled library {library} fails to load even when rebuilt "
                            f"({text})")
