"""Native solver code in a child process: a crash, a hang or heap damage inside a solver
library ends that child and comes back as an outcome, never as the caller's death.

Children are forked from helper processes of the caller, started on first use with
``sys.executable``: one per call in flight, so calls from several threads do not queue behind
each other, and up to ``_MAX_IDLE`` kept between calls. A helper imports the package and the solver libraries once and
runs no threads, so a fork of it is cheap (milliseconds) and safe. Forking the caller
would not be safe (its thread pools may hold locks at the fork), and ``multiprocessing``'s
``spawn``/``forkserver`` re-import the caller's ``__main__`` in every child, which runs an
unguarded user script again. The helper kills a child that outlives its time, and reports
how each child ended. Tasks and results travel as numpy arrays and JSON in files of a
per-call temporary folder, never as pickles. The helper ends when its caller does (its
request pipe closes). POSIX only, as the solver wheels are.

Protocol: one JSON line per message on two pipes. Helper -> caller, once: ``{"ready", "pid",
"module"}`` (the file of this module it imported, which must be the caller's). Caller ->
helper: ``{"task": "module:function", "dir", "cwd", "time_left": s, "kill_after": s, "fault"}``.
Helper -> caller: ``{"pid", "ended": "exit"|"signal"|"killed", "code", "signal", "wall_s"}``.
The child works in the caller's ``cwd``, runs ``function(payload, time_left, dir) -> dict`` on
``dir/in`` and writes the dict (or the exception it raised) to ``dir/out``; its stdout and
stderr go to ``dir/log``.
"""

from __future__ import annotations

import atexit
import importlib
import json
import os
import select
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["ChildOutcome", "prestart", "read_payload", "run_in_child", "write_payload"]

# Imported once by the helper, so that a child starts with the solver libraries loaded.
PRELOAD = ("arm2air_opt.model.backends._scip", "arm2air_opt.model.backends._highs", "pyscipopt", "highspy")
# Solvers run single-threaded here; pinned before any library reads them.
THREAD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
_START_TIMEOUT_S = 120.0   # the helper's imports, on a loaded machine
_REPLY_SLACK_S = 10.0      # beyond kill_after before the helper itself counts as stuck
_MAGIC = b"A2APAYLOAD1\n"

# Test seam, never set in use: the next children die this way ("SIGSEGV", "SIGABRT", ...),
# or "hang", or "raise", before they run their task.
_fault_for_tests: str | None = None


@dataclass(frozen=True)
class ChildOutcome:
    """How a child ended. ``kind``: ``ok`` (``result`` holds the task's dict), ``error``
    (the task raised: ``error_type`` and ``message``), ``crashed`` (died by ``signal`` or
    exited without a result), ``timeout`` (killed at ``kill_after``). ``log_tail``: the last
    lines the child printed. ``overhead_s``: wall time of the call minus the task's own."""

    kind: str
    result: dict | None
    message: str
    error_type: str | None
    signal: str | None
    wall_s: float
    task_s: float | None
    log_tail: str
    log: str

    @property
    def overhead_s(self) -> float | None:
        return None if self.task_s is None else max(self.wall_s - self.task_s, 0.0)


# --------------------------------------------------------------------------------------
# Payloads: a flat dict of numeric arrays and JSON values, in one file


def write_payload(path, payload: dict) -> None:
    """Write ``{name: ndarray | JSON value}``; arrays must be numeric or boolean."""
    arrays, values = [], {}
    for name, value in payload.items():
        if isinstance(value, np.ndarray):
            if value.dtype.hasobject or value.dtype.kind not in "biuf":
                raise TypeError(f"payload array {name!r} has dtype {value.dtype}; only numbers and booleans travel")
            arrays.append((name, np.ascontiguousarray(value)))
        else:
            values[name] = value
    header = json.dumps({"values": values, "arrays": [[n, a.dtype.str, list(a.shape)] for n, a in arrays]},
                        default=_json_scalar).encode()
    with open(path, "wb") as f:
        f.write(_MAGIC + len(header).to_bytes(8, "little") + header)
        for _, a in arrays:
            f.write(a.tobytes())


def read_payload(path) -> dict:
    data = Path(path).read_bytes()
    if not data.startswith(_MAGIC):
        raise ValueError(f"{path}: not a payload file")
    at = len(_MAGIC)
    size = int.from_bytes(data[at:at + 8], "little")
    header = json.loads(data[at + 8:at + 8 + size])
    at += 8 + size
    out = dict(header["values"])
    for name, dtype, shape in header["arrays"]:
        dt = np.dtype(dtype)
        if dt.hasobject or dt.kind not in "biuf":
            raise ValueError(f"{path}: array {name!r} has dtype {dt}")
        count = int(np.prod(shape, dtype=np.int64))
        out[name] = np.frombuffer(data, dtype=dt, count=count, offset=at).reshape(shape).copy()
        at += count * dt.itemsize
    return out


def _json_scalar(value):
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"{type(value).__name__} cannot travel to a child process")


# --------------------------------------------------------------------------------------
# The caller's side


def package_root() -> Path:
    """The folder that holds this copy of the ``arm2air_opt`` package."""
    return Path(__file__).resolve().parents[2]


class _Helper:
    """The caller's handle on its helper process."""

    def __init__(self):
        req_r, self.req_w = os.pipe()
        self.rep_r, rep_w = os.pipe()
        self.stderr = tempfile.TemporaryFile()
        # The helper must import this very copy of the package: it starts in the folder
        # that holds it (first on the path of ``-c``), and says which copy it imported.
        root = str(package_root())
        env = {**os.environ, **THREAD_ENV, "LIBC_FATAL_STDERR_": "1",
               "PYTHONPATH": os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH")) if p)}
        code = f"from arm2air_opt.model._isolate import _serve; _serve({req_r}, {rep_w})"
        try:
            self.proc = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.DEVNULL,
                                         stdout=self.stderr, stderr=self.stderr, env=env, cwd=root,
                                         pass_fds=(req_r, rep_w), close_fds=True)
        finally:
            os.close(req_r)
            os.close(rep_w)
        self.owner = os.getpid()
        self.ready = False
        self.buffer = b""

    def alive(self) -> bool:
        return self.owner == os.getpid() and self.proc.poll() is None

    def read_line(self, timeout: float) -> dict | None:
        """The next message, or None at timeout; EOFError when the helper has gone."""
        end = time.perf_counter() + timeout
        while b"\n" not in self.buffer:
            left = end - time.perf_counter()
            if left <= 0 or not select.select([self.rep_r], [], [], left)[0]:
                return None
            chunk = os.read(self.rep_r, 65536)
            if not chunk:
                raise EOFError
            self.buffer += chunk
        line, self.buffer = self.buffer.split(b"\n", 1)
        return json.loads(line)

    def wait_ready(self) -> None:
        if not self.ready:
            hello = self.read_line(_START_TIMEOUT_S)
            if hello is None:
                raise TimeoutError(f"the solver helper process did not start within {_START_TIMEOUT_S:g} s")
            if hello["module"] != str(Path(__file__).resolve()):
                raise RuntimeError(f"the solver helper process imported {hello['module']}, not {Path(__file__).resolve()}")
            self.ready = True

    def send(self, message: dict) -> None:
        data = (json.dumps(message) + "\n").encode()
        while data:
            data = data[os.write(self.req_w, data):]

    def stop(self) -> None:
        """Kill it and reap it, so that it never counts as alive again."""
        self.proc.kill()
        self.proc.wait()

    def why_gone(self) -> str:
        code = self.proc.wait()
        self.stderr.seek(0)
        tail = _tail(self.stderr.read().decode(errors="replace"))
        return f"the solver helper process ended ({_describe_code(code)})" + (f": {tail}" if tail else "")

    def close(self) -> None:
        if self.owner != os.getpid():
            return                                  # a forked copy: the helper is its parent's
        for fd in (self.req_w, self.rep_r):
            try:
                os.close(fd)
            except OSError:
                pass
        try:
            self.proc.wait(timeout=2.0)             # it ends at the closed pipe
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self.stderr.close()


# Helpers with no call in flight. A call takes one (or starts one) for itself, so calls from
# several threads run side by side, each in its own child, and none waits in another's queue.
_lock = threading.Lock()
_idle: list[_Helper] = []
_MAX_IDLE = 4           # kept for later calls; a helper returned beyond that is closed


def _take_helper() -> _Helper:
    with _lock:
        while _idle:
            helper = _idle.pop()
            if helper.alive():
                return helper
            helper.close()
        return _Helper()        # starts it; its readiness is awaited outside the lock


def _give_back(helper: _Helper) -> None:
    with _lock:
        if helper.alive() and len(_idle) < _MAX_IDLE:
            _idle.append(helper)
            return
    helper.close()


def prestart() -> None:
    """Start a helper without waiting for it, so that its imports overlap other work."""
    with _lock:
        if not any(h.alive() for h in _idle):
            _idle.append(_Helper())


@atexit.register
def _close_helpers() -> None:
    with _lock:
        for helper in _idle:
            helper.close()
        _idle.clear()


def run_in_child(task: str, payload: dict, *, deadline: float, grace_s: float) -> ChildOutcome:
    """Run ``task`` (``"arm2air_opt.module:function"``) on ``payload`` in a fresh child.

    The task gets the time left to ``deadline`` (a ``time.perf_counter()`` value of this
    process), at least 0.01 s, and is killed ``grace_s`` after it. Calls from several threads
    each get a helper of their own.
    """
    module, _, function = task.partition(":")
    if not module.startswith("arm2air_opt.") or not function:
        raise ValueError(f"task {task!r} must name a function of an arm2air_opt module")
    t0 = time.perf_counter()
    helper = _take_helper()
    try:
        with tempfile.TemporaryDirectory(prefix="arm2air-child-") as folder:
            return _run(helper, task, payload, folder, deadline, grace_s, t0)
    finally:
        _give_back(helper)          # closed instead where the call killed it


def _run(helper: _Helper, task: str, payload: dict, folder: str, deadline: float, grace_s: float,
         t0: float) -> ChildOutcome:
    write_payload(os.path.join(folder, "in"), payload)
    try:
        helper.wait_ready()
        left = deadline - time.perf_counter()
        kill_after = max(left, 0.0) + grace_s
        helper.send({"task": task, "dir": folder, "cwd": _cwd(), "time_left": max(left, 0.01),
                     "kill_after": kill_after, "fault": _fault_for_tests})
        reply = helper.read_line(kill_after + _REPLY_SLACK_S)
    except (OSError, EOFError, TimeoutError, RuntimeError) as exc:
        return _helper_failed(helper, folder, t0, exc)
    except BaseException:                       # an interrupt: the helper's next answer would be stale
        helper.stop()
        raise
    if reply is None:                           # the helper itself is stuck: replace it
        helper.stop()
        return _outcome("timeout", None, f"the solver helper process did not answer within "
                        f"{kill_after + _REPLY_SLACK_S:.3g} s; stopped it", t0, folder)
    return _read_outcome(reply, folder, t0, kill_after)


def _cwd() -> str | None:
    try:
        return os.getcwd()
    except OSError:                                 # the caller's folder was removed
        return None


def _helper_failed(helper: _Helper, folder, t0, exc) -> ChildOutcome:
    message = helper.why_gone() if helper.proc.poll() is not None else str(exc)
    if helper.proc.poll() is None:
        helper.stop()
    return _outcome("crashed", None, message, t0, folder)


def _read_outcome(reply: dict, folder: str, t0: float, kill_after: float) -> ChildOutcome:
    out = os.path.join(folder, "out")
    if reply["ended"] == "killed":
        return _outcome("timeout", None, f"the solver process did not finish within {kill_after:.3g} s; killed it",
                        t0, folder)
    if reply.get("error"):
        return _outcome("crashed", None, reply["error"], t0, folder)
    if reply["ended"] == "signal":
        name = _signal_name(reply["signal"])
        return _outcome("crashed", None, f"the solver process died by signal {name}", t0, folder, signal=name)
    if reply["code"] != 0 or not os.path.exists(out):
        return _outcome("crashed", None, f"the solver process exited with code {reply['code']} and no result",
                        t0, folder)
    result = read_payload(out)
    task_s = result.pop("__task_s__", None)
    if "__error__" in result:
        return _outcome("error", None, result["__error__"], t0, folder, error_type=result["__error_type__"],
                        task_s=task_s)
    return _outcome("ok", result, "", t0, folder, task_s=task_s)


def _outcome(kind, result, message, t0, folder, *, signal=None, error_type=None, task_s=None) -> ChildOutcome:
    try:
        log = Path(folder, "log").read_text(errors="replace")
    except OSError:
        log = ""
    tail = _tail(log)
    if kind == "crashed" and tail:
        message += f" ({tail})"
    return ChildOutcome(kind, result, message, error_type, signal, time.perf_counter() - t0, task_s, tail, log)


def _tail(text: str, lines: int = 2, limit: int = 300) -> str:
    kept: list[str] = []
    for line in (line.strip() for line in text.splitlines()):
        if line and (not kept or kept[-1] != line):   # glibc prints its abort message twice
            kept.append(line)
    joined = " | ".join(kept[-lines:])
    return joined if len(joined) <= limit else "..." + joined[-limit:]


def _signal_name(number) -> str:
    try:
        return signal.Signals(int(number)).name
    except (TypeError, ValueError):
        return f"signal {number}"


def _describe_code(code: int) -> str:
    return f"signal {_signal_name(-code)}" if code < 0 else f"exit code {code}"


# --------------------------------------------------------------------------------------
# The helper's side


def _serve(req_fd: int, rep_fd: int) -> None:
    """The helper's loop: one forked child per request, reaped before the next."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)    # the caller decides what an interrupt stops
    for name in PRELOAD:
        try:
            importlib.import_module(name)
        except ImportError:
            pass                                    # the task reports the missing backend
    requests = os.fdopen(req_fd, "rb")
    reply = os.fdopen(rep_fd, "wb", buffering=0)
    reply.write(json.dumps({"ready": True, "pid": os.getpid(), "module": str(Path(__file__).resolve())}).encode()
                + b"\n")
    for line in requests:
        reply.write(json.dumps(_run_one(json.loads(line), (req_fd, rep_fd))).encode() + b"\n")


def _run_one(request: dict, protocol_fds) -> dict:
    done_r, done_w = os.pipe()                      # closes when the child ends, however it ends
    t0 = time.perf_counter()
    try:
        pid = os.fork()
    except OSError as exc:                          # out of processes or memory: this child never ran
        os.close(done_r)
        os.close(done_w)
        return {"pid": None, "ended": "exit", "code": None, "signal": None, "wall_s": 0.0,
                "error": f"could not fork the solver process: {exc}"}
    if pid == 0:
        os.close(done_r)
        _child(request, protocol_fds)               # never returns
    os.close(done_w)
    ended = select.select([done_r], [], [], request["kill_after"])[0]
    os.close(done_r)
    killed = False
    if not ended and os.waitpid(pid, os.WNOHANG) == (0, 0):
        os.kill(pid, signal.SIGKILL)
        killed = True
    _, status = os.waitpid(pid, 0)
    wall = time.perf_counter() - t0
    if killed:
        return {"pid": pid, "ended": "killed", "code": None, "signal": signal.SIGKILL.value, "wall_s": wall}
    if os.WIFSIGNALED(status):
        return {"pid": pid, "ended": "signal", "code": None, "signal": os.WTERMSIG(status), "wall_s": wall}
    return {"pid": pid, "ended": "exit", "code": os.waitstatus_to_exitcode(status), "signal": None, "wall_s": wall}


def _child(request: dict, protocol_fds) -> None:
    try:
        for fd in protocol_fds:
            os.close(fd)
        signal.signal(signal.SIGINT, signal.SIG_DFL)
        _die_with_parent()
        log = os.open(os.path.join(request["dir"], "log"), os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o600)
        os.dup2(log, 1)
        os.dup2(log, 2)
        os.close(log)
        try:
            os.chdir(request["cwd"])                # relative paths in options mean what they mean to the caller
        except (OSError, TypeError):
            pass
        t0 = time.perf_counter()
        try:
            _inject(request.get("fault"))
            module, _, function = request["task"].partition(":")
            fn = getattr(importlib.import_module(module), function)
            result = dict(fn(read_payload(os.path.join(request["dir"], "in")), request["time_left"], request["dir"]))
        except Exception as exc:                    # the task's own failure travels back as data
            result = {"__error__": f"{type(exc).__name__}: {exc}", "__error_type__": type(exc).__name__}
        result["__task_s__"] = time.perf_counter() - t0
        write_payload(os.path.join(request["dir"], "out"), result)
        code = 0
    except BaseException:
        code = 70
    os._exit(code)


def _inject(fault: str | None) -> None:
    if fault is None:
        return
    if fault == "hang":
        time.sleep(1e6)
    if fault == "raise":
        raise RuntimeError("fault injected for a test")
    os.kill(os.getpid(), getattr(signal, fault))


def _die_with_parent() -> None:
    """On Linux, have the kernel kill this child if the helper dies first (best effort)."""
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)     # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass
