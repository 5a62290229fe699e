"""The worker that computes the step refusals off the controller's control path, ROS-free:
RefusalWorker runs the calls it is given one at a time, in a child Python process of its own
(serve_refusal_calls) at a lower priority than the nodes (_lower_priority), or on its thread.
The supervisor (auv_controller_node.supervisor) hands it ControlLaw.step_refusal; nothing here
knows a law."""

from __future__ import annotations

import os
import pickle
import queue
import subprocess
import sys
import threading
from concurrent.futures import Future
from typing import Callable

# The niceness of the RefusalWorker's child process (SCHED_OTHER): below the nodes, which a
# verdict must not take the CPU from, but not so far below that a verdict waits for long on
# a loaded machine (benchmarks/step_refusal_gap.py).
REFUSAL_WORKER_NICE = 10


class RefusalWorker:
    """Runs the calls it is given one at a time, in order, away from the caller: the step
    refusals the supervisor must not wait for on the control path (ControlLaw.step_refusal
    flies the step: 0.06-2 s of CPU). `process` (default): in a child Python process of its
    own (started at the first call, about 1 s of imports; the call and its arguments pickled
    over a pipe), so that the computation never holds this process's GIL - a thread did:
    under a load of 10 on 2 cores the controller's commands then stopped for up to 1.08 s
    while a verdict was computed (benchmarks/step_refusal_gap.py). The child runs under
    SCHED_OTHER at nice REFUSAL_WORKER_NICE (a real-time node's SCHED_FIFO is not inherited)
    and ends when this process closes the pipe or ends. A call that cannot be pickled (a
    class local to a function or defined in __main__) or a child that fails runs on the
    worker's thread instead (counted in `thread_calls`). Without `process`: always the
    thread. A thread of this process waits for each answer, so `submit` never blocks."""

    def __init__(self, process: bool = True, name: str = 'step_refusal') -> None:
        self.process = process
        self.name = name
        self.thread_calls = 0                 # calls run on the thread instead of the child
        self._calls: queue.SimpleQueue = queue.SimpleQueue()
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()
        self._child: subprocess.Popen | None = None

    def submit(self, call: Callable[..., object], *args: object) -> Future:
        """A future of call(*args); cancel() it while it waits to leave it out."""
        future: Future = Future()
        self._calls.put((future, call, args))
        with self._lock:
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, name=self.name,
                                                daemon=True)
                self._thread.start()
        return future

    def close(self) -> None:
        """Stop the child process (if any); a later call starts another."""
        with self._lock:
            child, self._child = self._child, None
        if child is not None:
            child.kill()
            child.wait(1.0)

    def _run(self) -> None:
        while True:
            future, call, args = self._calls.get()
            if not future.set_running_or_notify_cancel():
                continue                      # cancelled while it waited
            try:
                result = self._call(call, args)
            except BaseException as exc:      # the supervisor turns it into a refusal
                future.set_exception(exc)
            else:
                future.set_result(result)

    def _call(self, call: Callable[..., object], args: tuple) -> object:
        if self.process:
            try:
                request = pickle.dumps((call, args))
            except (pickle.PicklingError, AttributeError, TypeError):
                pass                          # not importable by name: the thread
            else:
                ok, value = self._in_child(request)
                if ok is not None:            # None: the child could not run it
                    if not ok:
                        raise RuntimeError(value)
                    return value
        self.thread_calls += 1
        return call(*args)

    def _in_child(self, request: bytes) -> tuple[bool | None, object]:
        """The child's (ok, value) for a pickled (call, args), the child started if need be;
        (None, why) when it cannot be started, ends meanwhile (the next call starts another)
        or cannot unpickle the call."""
        try:
            child = self._started()
            pickle.dump(request, child.stdin)
            child.stdin.flush()
            return pickle.load(child.stdout)
        except (OSError, EOFError, pickle.UnpicklingError) as exc:
            self.close()
            return None, repr(exc)

    def _started(self) -> subprocess.Popen:
        with self._lock:
            if self._child is None or self._child.poll() is not None:
                environment = dict(os.environ, PYTHONPATH=os.pathsep.join(
                    p for p in sys.path if p))    # the modules this process imports
                # A session of its own and SIGINT ignored from its first line: a Ctrl-C at
                # the terminal stops the node, which closes the pipe; the child then ends
                # at EOF, never with a KeyboardInterrupt traceback of its own.
                self._child = subprocess.Popen(
                    [sys.executable, '-c', 'import signal; signal.signal(signal.SIGINT, '
                     'signal.SIG_IGN); from auv_controller_node.refusal_worker import '
                     'serve_refusal_calls; serve_refusal_calls()'],
                    stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=environment,
                    start_new_session=True)
                _lower_priority(self._child.pid)  # before it imports numpy: not as FIFO
            return self._child


def _lower_priority(pid: int) -> None:
    """Process `pid` under SCHED_OTHER at nice REFUSAL_WORKER_NICE (a real-time node runs
    under SCHED_FIFO, which a child inherits); as it was where that is not allowed."""
    try:
        if hasattr(os, 'sched_setscheduler'):
            os.sched_setscheduler(pid, os.SCHED_OTHER, os.sched_param(0))
        os.setpriority(os.PRIO_PROCESS, pid, REFUSAL_WORKER_NICE)
    except OSError:
        pass                                  # still off the caller's path


def serve_refusal_calls() -> None:
    """The RefusalWorker's child: pickled (call, args) in on stdin, (True, result) or (False,
    error) out on stdout - (None, why) for a call it cannot unpickle (a class of the parent's
    __main__) - until stdin ends; anything else written to stdout goes to stderr."""
    _lower_priority(0)                        # (the parent did; in case it could not)
    requests, answers = sys.stdin.buffer, os.fdopen(os.dup(1), 'wb')
    os.dup2(2, 1)
    while True:
        try:
            request = pickle.load(requests)
        except EOFError:
            return
        try:
            call, args = pickle.loads(request)
        except Exception as exc:              # not importable here: the parent's thread
            answer: tuple[bool | None, object] = (None, f'{type(exc).__name__}: {exc}')
        else:
            try:
                answer = (True, call(*args))
            except Exception as exc:
                answer = (False, f'{type(exc).__name__}: {exc}')
        pickle.dump(answer, answers)
        answers.flush()
