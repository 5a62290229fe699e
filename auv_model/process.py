"""How a node's process is scheduled (ROS-free): the CPUs it may run on and real-time
scheduling, from two start-up parameters every node can declare.

- `cpu_affinity`: a CPU list as the kernel writes one ('0', '0,1', '0-3', '0-1,3'); empty
  leaves the affinity as the process inherited it (every CPU the OS allows it).
- `realtime_priority`: 0 leaves the scheduling as inherited (normal, SCHED_OTHER, unless the
  node was started under `chrt`); 1-99 puts the process under SCHED_FIFO at that priority, so
  a runnable node preempts every normal process (CPU hogs, other loops) at once.

`apply_process_policy` applies both to every thread the process has at the call (Linux sets
affinity and policy per thread; threads created later inherit them) and returns one line
saying what it did or why not. It never raises: a container without CAP_SYS_NICE (EPERM), a
CPU set outside the cgroup's (EINVAL) or an OS without these calls (not Linux) leave the
process as it was and say so. Under SCHED_FIFO the kernel's real-time throttling
(/proc/sys/kernel/sched_rt_runtime_us, 950 ms per second by default) still leaves normal
processes 5 % of each CPU, so a thread that spins cannot lock the machine up.
"""

from __future__ import annotations

import errno
import os
import sys
from dataclasses import dataclass
from typing import Any, Callable

from auv_model.params import ParamSpec

MAX_CPU_INDEX = 1023                 # CPU_SETSIZE - 1 of glibc
MAX_REALTIME_PRIORITY = 99           # sched_get_priority_max(SCHED_FIFO) on Linux

PROCESS_PARAMETERS = (
    ParamSpec('cpu_affinity', 'string', '',
              "CPUs this node's threads may run on, as a CPU list: '0', '0,1', '0-3'; empty = "
              'unchanged (every CPU the OS allows); applied at start-up, the outcome logged',
              read_only=True),
    ParamSpec('realtime_priority', 'integer', 0,
              '0 = normal scheduling (as inherited); 1-99 = SCHED_FIFO at this priority for '
              "every thread of the node (needs CAP_SYS_NICE or 'ulimit -r'; where the OS "
              'refuses, the node runs normally and logs why)',
              minimum=0, maximum=MAX_REALTIME_PRIORITY, read_only=True),
)

_CPU_LIST_FORMAT = "a CPU list such as '0', '0,1' or '0-3' (empty: unchanged)"


def parse_cpu_list(text: str) -> frozenset[int] | None:
    """The CPU indices of a CPU list ('0-1,3' -> {0, 1, 3}); None for an empty list
    (unchanged). ValueError naming cpu_affinity and what is valid otherwise."""
    if not text.strip():
        return None
    cpus: set[int] = set()
    for item in text.split(','):
        first, dash, last = item.strip().partition('-')
        if not (_is_index(first) and (_is_index(last) if dash else True)):
            raise ValueError(f'cpu_affinity = {text!r}: must be {_CPU_LIST_FORMAT}')
        low, high = int(first), int(last if dash else first)
        if low > high or high > MAX_CPU_INDEX:
            raise ValueError(f'cpu_affinity = {text!r}: must be {_CPU_LIST_FORMAT}, ascending '
                             f'ranges of indices 0 to {MAX_CPU_INDEX}')
        cpus.update(range(low, high + 1))
    return frozenset(cpus)


def _is_index(text: str) -> bool:
    """ASCII digits only (str.isdigit accepts '²' and other digits int() refuses or reads)."""
    return text.isascii() and text.isdigit()


def format_cpu_list(cpus: frozenset[int] | set[int]) -> str:
    """The CPU list of a set of indices, as the kernel writes it ({0, 1, 3} -> '0-1,3')."""
    ranges: list[str] = []
    ordered = sorted(cpus)
    start = previous = None
    for cpu in [*ordered, None]:
        if cpu is not None and previous is not None and cpu == previous + 1:
            previous = cpu
            continue
        if start is not None:
            ranges.append(str(start) if start == previous else f'{start}-{previous}')
        start = previous = cpu
    return ','.join(ranges)


@dataclass(frozen=True)
class ProcessPolicy:
    """What to apply: the CPUs (None: unchanged) and the SCHED_FIFO priority (0: none)."""

    cpus: frozenset[int] | None = None
    realtime_priority: int = 0

    @classmethod
    def from_parameters(cls, cpu_affinity: str, realtime_priority: int) -> ProcessPolicy:
        """From the two parameters' values; ValueError naming the key and what is valid."""
        cpus = parse_cpu_list(cpu_affinity)
        if isinstance(realtime_priority, bool) or not isinstance(realtime_priority, int) \
                or not 0 <= realtime_priority <= MAX_REALTIME_PRIORITY:
            raise ValueError(f'realtime_priority = {realtime_priority!r}: must be an integer '
                             f'in [0, {MAX_REALTIME_PRIORITY}] (0: normal scheduling)')
        return cls(cpus, realtime_priority)


def thread_ids(pid: int = 0) -> list[int]:
    """The thread ids of process `pid` (0: this one) from /proc; [pid] where there is none."""
    try:
        return sorted(int(t) for t in os.listdir(f'/proc/{pid or "self"}/task'))
    except OSError:
        return [pid]


def _threads(count: int) -> str:
    return f'{count} thread' + ('' if count == 1 else 's')


def _os_reason(exc: OSError) -> str:
    name = errno.errorcode.get(exc.errno or 0, 'error')
    return f'{name}: {exc.strerror or exc}'


def _refusal(what: str, refused: OSError, why: str, done: int, threads: int,
             unchanged: str) -> str:
    """'<what> not applied (<errno>: <reason><why>) ...': after how many threads, or that
    nothing changed."""
    where = f' after {done} of {_threads(threads)}' if done else f'; {unchanged}'
    return f'{what} not applied ({_os_reason(refused)}{why}){where}'


def _for_each_thread(threads: list[int], call: Callable[[int], Any]
                     ) -> tuple[int, OSError | None]:
    """call(tid) for each thread: (threads done, the first refusal). A thread that ended in
    between (ESRCH) is skipped; the first other error stops (the OS refuses them all alike)."""
    done = 0
    for tid in threads:
        try:
            call(tid)
        except ProcessLookupError:
            continue
        except OSError as exc:
            return done, exc
        done += 1
    return done, None


def _apply_affinity(cpus: frozenset[int], threads: list[int], system: Any) -> str:
    shown = format_cpu_list(cpus)
    if not hasattr(system, 'sched_setaffinity'):
        return f'cpu_affinity {shown} not applied: not supported on {sys.platform}'
    done, refused = _for_each_thread(threads, lambda tid: system.sched_setaffinity(tid, cpus))
    if refused is not None:
        why = '; none of these CPUs is available to this process' \
            if refused.errno == errno.EINVAL else ''
        return _refusal(f'cpu_affinity {shown}', refused, why, done, len(threads),
                        'affinity unchanged')
    try:
        effective = format_cpu_list(system.sched_getaffinity(threads[0] if threads else 0))
    except OSError:
        effective = shown
    return f'CPU affinity {effective} on {_threads(done)}'


def _apply_priority(priority: int, threads: list[int], system: Any) -> str:
    if not hasattr(system, 'sched_setscheduler'):
        return f'realtime_priority {priority} not applied: not supported on {sys.platform}'
    parameter = system.sched_param(priority)
    done, refused = _for_each_thread(
        threads, lambda tid: system.sched_setscheduler(tid, system.SCHED_FIFO, parameter))
    if refused is not None:
        why = (f'; needs CAP_SYS_NICE or an RLIMIT_RTPRIO of at least {priority} '
               "('ulimit -r')") if refused.errno == errno.EPERM else ''
        return _refusal(f'realtime_priority {priority}', refused, why, done, len(threads),
                        'normal scheduling kept')
    return f'SCHED_FIFO priority {priority} on {_threads(done)}'


def apply_process_policy(policy: ProcessPolicy, pid: int = 0, system: Any = os,
                         threads: Callable[[int], list[int]] = thread_ids) -> str:
    """Apply `policy` to every thread of process `pid` (0: this one) with `system`'s
    sched_setaffinity / sched_setscheduler (the os module; a stand-in in tests); one line
    saying what was done and what was refused, and why. Never raises."""
    if policy.cpus is None and policy.realtime_priority == 0:
        return 'process scheduling unchanged (cpu_affinity empty, realtime_priority 0)'
    tids = threads(pid)
    parts = []
    if policy.cpus is not None:
        parts.append(_apply_affinity(policy.cpus, tids, system))
    if policy.realtime_priority > 0:
        parts.append(_apply_priority(policy.realtime_priority, tids, system))
    else:
        parts.append('normal scheduling (realtime_priority 0)')
    return '; '.join(parts)
