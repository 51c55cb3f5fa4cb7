"""Fits in a process of their own, so that nothing a fit does can hold the recorder up.

    main process                                       fit process (python -c "...fitter import serve")
    FitWorker.submit(series, rig, model, diagnose)
       -> Future; a dispatcher thread sends the job  -> pickle on stdin -> fit / diagnose
          and waits for the answer                   <- pickle on stdout (the result, or the error)
    FitWorker.abandon(): the process is killed at once; every unfinished Future gets FitAbandoned

Why a process and not a thread: a fit of a long swing at a high rate takes minutes and gigabytes
(147 s and 5 GB for 600 s at 1 kHz); a thread can be neither stopped nor made to give the memory
back, a process can (a signal then ends the recorder within the 2 s it promises, and the fit's
memory goes back to the system when the process ends). The process starts once (`prestart`, while
the first swing is recorded) and serves one fit after another; it ignores SIGINT, SIGTERM and
SIGHUP (the recorder decides when fits end) and runs in a session of its own, so a terminal's
Ctrl-C or hang-up reaches only the recorder. It ends when its stdin closes or its parent dies.
The same code, the same library and one BLAS thread: a fit gives the same bits as in the recorder.

The swing coach (station.diagnosis.coach) runs in a second such process (`coach_worker`), so that
its requests never wait behind a long fit: FitWorker.submit_coach(series, rig, model, target). It
runs at a lower CPU priority (COACH_NICENESS): on a busy machine the recorder and the fits come first.
"""
from __future__ import annotations

import os
import pickle
import signal
import subprocess
import sys
import threading
from collections import deque
from concurrent.futures import Future
from pathlib import Path
from typing import Any

from ..errors import FitError

PARENT_POLL = 0.5  # [s] how often the fit process checks that the recorder is still there
COACH_NICENESS = 10
"""The swing coach's process runs this much nicer than the recorder (advice may wait, fits not)."""


class FitAbandoned(FitError):
    """A fit that was stopped before it finished (the recorder was asked to stop)."""


def _job(series, rig, model: str, diagnose: bool):
    """The swing's fit (FitResult, None); with `diagnose`, the diagnosis's final fit and the diagnosis."""
    if diagnose:
        from ..diagnosis.engine import diagnose as run_diagnosis
        d = run_diagnosis(series, rig, model)
        return d.fit, d
    from ..estimation import fit
    return fit(series, rig, model=model), None


COACH_JOB = "coach"
"""The first item of a coach job (a fit job's first item is the series)."""


WARM_JOB = "warm"
"""The first item of a warm-up job: (WARM_JOB, rig, model)."""


def _warm(rig, model: str) -> bool:
    """Load the compiled kernels a fit of `model` runs (station.estimation.load_kernels): the
    first swing's fit then does not pay the load (0.1-0.2 s) after the swing has ended. Nothing
    else is imported (no simulator, no files): the process holds what its first fit would hold.
    Never fails: a fit meeting the same fault says so. Answers True (the dispatcher takes an
    answer of None for a process that died)."""
    try:
        from ..estimation import load_kernels
        load_kernels(rig, model)
    except Exception:  # noqa: BLE001 - a warm-up only
        pass
    return True


def _run(args: tuple):
    """A job's answer: the coach's Coaching for a COACH_JOB, True for a WARM_JOB (the kernels
    loaded), else the fit of `_job`."""
    if isinstance(args[0], str) and args[0] == COACH_JOB:
        from ..diagnosis.coach import coach
        return coach(*args[1:])
    if isinstance(args[0], str) and args[0] == WARM_JOB:
        return _warm(*args[1:])
    return _job(*args)


def _picklable(e: BaseException) -> BaseException:
    try:
        pickle.loads(pickle.dumps(e))
        return e
    except Exception:  # noqa: BLE001 - any exception must reach the recorder as one line
        return RuntimeError(f"{type(e).__name__}: {e}")


def _watch_parent(parent: int) -> None:
    while True:
        threading.Event().wait(PARENT_POLL)
        if os.getppid() != parent:
            os._exit(1)


def serve(niceness: int = 0) -> None:
    """The fit process: read (series, rig, model, diagnose) jobs from stdin, answer each on stdout
    with (True, result) or (False, exception); niceness : added to the process's nice value."""
    if niceness:
        try:
            os.nice(niceness)
        except OSError:
            pass
    for name in ("SIGINT", "SIGTERM", "SIGHUP"):
        if hasattr(signal, name):
            signal.signal(getattr(signal, name), signal.SIG_IGN)
    answers = os.fdopen(os.dup(sys.stdout.fileno()), "wb")
    os.dup2(sys.stderr.fileno(), sys.stdout.fileno())   # a stray print must not corrupt the answers
    jobs = sys.stdin.buffer
    threading.Thread(target=_watch_parent, args=(os.getppid(),), daemon=True).start()
    import station.estimation  # noqa: F401 - loaded before the first job comes
    while True:
        try:
            args = pickle.load(jobs)
        except EOFError:
            return
        try:
            answer: tuple[bool, Any] = (True, _run(args))
        except BaseException as e:  # noqa: BLE001 - every failure is the job's answer
            answer = (False, _picklable(e))
        pickle.dump(answer, answers, protocol=pickle.HIGHEST_PROTOCOL)
        answers.flush()


class FitWorker:
    """Runs fits one after another in a fit process; see the module docstring."""

    def __init__(self, niceness: int = 0) -> None:
        self.niceness = int(niceness)   # added to the fit process's nice value
        self._lock = threading.Condition()
        self._jobs: deque[tuple[Future, tuple]] = deque()
        self._proc: subprocess.Popen | None = None
        self._thread: threading.Thread | None = None
        self._warm = False      # start the process even without a job (prestart)
        self._closed = False
        self._generation = 0    # incremented by abandon(): answers of an older process are void

    def submit(self, series, rig, model: str, diagnose: bool = False) -> Future:
        """A Future of the fit of series: (FitResult, the diagnosis or None)."""
        future: Future = Future()
        with self._lock:
            self._closed = False
            self._jobs.append((future, (series, rig, model, diagnose)))
            self._wake()
        return future

    def submit_coach(self, series, rig, model: str, target: float) -> Future:
        """A Future of the swing coach's view of series (station.diagnosis.coach.Coaching);
        target : the target of every relative sigma [%]."""
        future: Future = Future()
        with self._lock:
            self._closed = False
            self._jobs.append((future, (COACH_JOB, series, rig, model, float(target))))
            self._wake()
        return future

    def prestart(self, rig=None, model: str | None = None) -> None:
        """Start the fit process now, so that the first fit does not wait for it; with the rig and
        the model the fits will use, also load their kernels there (`_warm`)."""
        with self._lock:
            self._closed = False
            self._warm = True
            if rig is not None and model is not None:
                self._jobs.append((Future(), (WARM_JOB, rig, model)))
            self._wake()

    def cpu_seconds(self) -> float | None:
        """CPU time the fit process has used [s] (user + system); None if unknown (no process, or
        no /proc to read it from)."""
        proc = self._proc
        if proc is None:
            return None
        try:
            with open(f"/proc/{proc.pid}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
            return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
        except (OSError, IndexError, ValueError, AttributeError):
            return None

    def abandon(self) -> None:
        """Kill the fit process at once; every fit not finished ends with FitAbandoned."""
        with self._lock:
            self._generation += 1
            proc, self._proc = self._proc, None
            pending = list(self._jobs)
            self._jobs.clear()
            self._warm = False
            self._lock.notify_all()
        if proc is not None:
            _kill(proc)
        for future, _ in pending:
            if future.set_running_or_notify_cancel():
                future.set_exception(FitAbandoned("abandoned: the recorder stopped before the fit began"))

    def close(self) -> None:
        """Abandon whatever the fit process does and let it and the dispatcher end."""
        with self._lock:
            self._closed = True
        self.abandon()

    def _wake(self) -> None:
        if self._thread is None or not self._thread.is_alive():
            self._thread = threading.Thread(target=self._dispatch, name="fit-dispatch", daemon=True)
            self._thread.start()
        self._lock.notify_all()

    def _dispatch(self) -> None:
        """The dispatcher thread: one job at a time to the fit process, its answer to the Future."""
        while True:
            with self._lock:
                while not self._closed and not self._jobs and not (self._warm and self._proc is None):
                    self._lock.wait()
                if self._closed:
                    return
                if self._proc is None or self._proc.poll() is not None:
                    self._proc = _start(self.niceness)
                self._warm = False
                if not self._jobs:
                    continue
                future, args = self._jobs.popleft()
                proc, generation = self._proc, self._generation
                if not future.set_running_or_notify_cancel():
                    continue
            try:
                pickle.dump(args, proc.stdin, protocol=pickle.HIGHEST_PROTOCOL)
                proc.stdin.flush()
                ok, value = pickle.load(proc.stdout)
            except (OSError, EOFError, pickle.UnpicklingError, ValueError):
                ok, value = False, None
            with self._lock:
                void = generation != self._generation
                if value is None and not void and self._proc is proc:
                    self._proc = None    # the process died: the next job gets a new one
            if void:
                future.set_exception(FitAbandoned("abandoned: the recorder stopped before the fit finished"))
            elif value is None and not ok:
                try:   # the pipe's end can be seen before the process is reaped: wait for its status
                    code = proc.wait(1.0)
                except subprocess.TimeoutExpired:
                    code = None
                _kill(proc)
                future.set_exception(FitError(
                    f"the fit process ended (exit status {code}"
                    + (", killed: out of memory?" if code == -signal.SIGKILL else "") + ")"))
            elif ok:
                future.set_result(value)
            else:
                future.set_exception(value)


def _start(niceness: int = 0) -> subprocess.Popen:
    root = str(Path(__file__).resolve().parents[2])
    env = dict(os.environ)
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    return subprocess.Popen([sys.executable, "-c", f"from station.live.fitter import serve; serve({int(niceness)})"],
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=None, env=env,
                            start_new_session=True, close_fds=True)


def _kill(proc: subprocess.Popen) -> None:
    """Kill the fit process and reap it (its stdout is left to the dispatcher, which may be reading)."""
    try:
        proc.kill()
        proc.wait(5)
    except (OSError, subprocess.TimeoutExpired):
        pass
    try:
        proc.stdin.close()
    except OSError:
        pass


_shared: dict[str, FitWorker] = {}   # "fit", "coach": the process's workers
_shared_lock = threading.Lock()


def _process_worker(kind: str, niceness: int = 0) -> FitWorker:
    with _shared_lock:
        if kind not in _shared:
            _shared[kind] = FitWorker(niceness)
            import atexit
            atexit.register(_shared[kind].close)
        return _shared[kind]


def shared_worker() -> FitWorker:
    """The process's fit worker (one fit process however many pipelines run one after another)."""
    return _process_worker("fit")


def coach_worker() -> FitWorker:
    """The process's swing-coach worker: a fit process of its own, beside the fits' (module docstring)."""
    return _process_worker("coach", COACH_NICENESS)
