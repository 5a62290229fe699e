"""auv_model.process: the cpu_affinity and realtime_priority parameters are checked with a
reason that names the key, and apply_process_policy applies them to every thread, or says why
not (EPERM in a container, EINVAL for CPUs the process may not use, not Linux), never
raising. The OS calls are a stand-in where a refusal is needed; the real calls (the suite runs
on Linux) are made on a child process, so nothing of the test process changes."""

from __future__ import annotations

import errno
import os
import subprocess
import sys
from types import SimpleNamespace
from typing import Iterator

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from auv_model.params import declared_parameters
from auv_model.process import (MAX_CPU_INDEX, PROCESS_PARAMETERS, ProcessPolicy,
                               apply_process_policy, format_cpu_list, parse_cpu_list,
                               thread_ids)


class FakeScheduling:
    """The os calls apply_process_policy makes, recorded; `refuse` (an errno) for the call
    named `refused` on every thread, or ESRCH for the threads in `gone`."""

    SCHED_FIFO = os.SCHED_FIFO if hasattr(os, 'SCHED_FIFO') else 1

    def __init__(self, refused: str = '', refuse: int = 0, gone: tuple[int, ...] = ()) -> None:
        self.refused, self.refuse, self.gone = refused, refuse, gone
        self.affinity: dict[int, frozenset[int]] = {}
        self.policy: dict[int, tuple[int, int]] = {}

    def _check(self, call: str, tid: int) -> None:
        if tid in self.gone:
            raise ProcessLookupError(errno.ESRCH, os.strerror(errno.ESRCH))
        if call == self.refused:
            raise OSError(self.refuse, os.strerror(self.refuse))

    def sched_setaffinity(self, tid: int, cpus: frozenset[int]) -> None:
        self._check('affinity', tid)
        self.affinity[tid] = frozenset(cpus)

    def sched_getaffinity(self, tid: int) -> frozenset[int]:
        return self.affinity[tid]

    @staticmethod
    def sched_param(priority: int) -> SimpleNamespace:
        return SimpleNamespace(sched_priority=priority)

    def sched_setscheduler(self, tid: int, policy: int, parameter: SimpleNamespace) -> None:
        self._check('scheduler', tid)
        self.policy[tid] = (policy, parameter.sched_priority)


THREADS = (101, 102, 103)


def apply(policy: ProcessPolicy, system: object) -> str:
    return apply_process_policy(policy, pid=100, system=system, threads=lambda pid: [*THREADS])


# --- the parameters -------------------------------------------------------------------------
def test_parameters_default_to_unchanged_scheduling() -> None:
    specs = declared_parameters([('', PROCESS_PARAMETERS)])
    assert {name: spec.default for name, spec in specs.items()} == {
        'cpu_affinity': '', 'realtime_priority': 0}
    assert all(spec.read_only for spec in specs.values())
    assert ProcessPolicy.from_parameters('', 0) == ProcessPolicy(None, 0)
    with pytest.raises(ValueError, match=r'realtime_priority = 100: must be an integer in '):
        specs['realtime_priority'].validate(100)


@pytest.mark.parametrize('text, cpus', [('0', {0}), ('0,1', {0, 1}), (' 0-3 ', {0, 1, 2, 3}),
                                        ('0-1,3', {0, 1, 3}), ('2,2', {2}), ('  ', None)])
def test_cpu_lists_parse(text: str, cpus: set[int] | None) -> None:
    assert parse_cpu_list(text) == (None if cpus is None else frozenset(cpus))


@pytest.mark.parametrize('text', ['a', '0,', '-1', '1-0', '0-', '0;1', '0 1', '1.5',
                                  f'0-{MAX_CPU_INDEX + 1}', '\N{SUPERSCRIPT TWO}',
                                  '\N{ARABIC-INDIC DIGIT THREE}'])
def test_malformed_cpu_lists_are_refused_naming_the_key(text: str) -> None:
    with pytest.raises(ValueError, match=r"^cpu_affinity = .*: must be a CPU list such as"):
        ProcessPolicy.from_parameters(text, 0)


@pytest.mark.parametrize('priority', [-1, 100, True, 1.0])
def test_out_of_range_priorities_are_refused_naming_the_key(priority: object) -> None:
    with pytest.raises(ValueError, match=r'^realtime_priority = .*: must be an integer in '
                                         r'\[0, 99\]'):
        ProcessPolicy.from_parameters('', priority)


@settings(max_examples=200)
@given(st.frozensets(st.integers(0, MAX_CPU_INDEX), min_size=1, max_size=40))
def test_a_cpu_list_round_trips(cpus: frozenset[int]) -> None:
    text = format_cpu_list(cpus)
    assert parse_cpu_list(text) == cpus
    assert len(text.split(',')) <= len(cpus)       # consecutive indices as one range


# --- applying it, with the OS calls stood in --------------------------------------------
def test_both_are_applied_to_every_thread() -> None:
    system = FakeScheduling()
    report = apply(ProcessPolicy(frozenset({0, 1}), 10), system)
    assert system.affinity == dict.fromkeys(THREADS, frozenset({0, 1}))
    assert system.policy == dict.fromkeys(THREADS, (system.SCHED_FIFO, 10))
    assert report == 'CPU affinity 0-1 on 3 threads; SCHED_FIFO priority 10 on 3 threads'


def test_nothing_to_do_touches_nothing() -> None:
    system = FakeScheduling()
    assert 'unchanged' in apply(ProcessPolicy(), system)
    assert not system.affinity and not system.policy


def test_eperm_keeps_normal_scheduling_and_says_why() -> None:
    system = FakeScheduling(refused='scheduler', refuse=errno.EPERM)
    report = apply(ProcessPolicy(frozenset({1}), 50), system)
    assert system.affinity == dict.fromkeys(THREADS, frozenset({1}))     # that part worked
    assert not system.policy
    assert report == ('CPU affinity 1 on 3 threads; realtime_priority 50 not applied (EPERM: '
                      'Operation not permitted; needs CAP_SYS_NICE or an RLIMIT_RTPRIO of at '
                      "least 50 ('ulimit -r')); normal scheduling kept")


def test_cpus_outside_the_allowed_set_leave_the_affinity() -> None:
    system = FakeScheduling(refused='affinity', refuse=errno.EINVAL)
    report = apply(ProcessPolicy(frozenset({7}), 0), system)
    assert not system.affinity
    assert report.startswith('cpu_affinity 7 not applied (EINVAL: Invalid argument; none of '
                             'these CPUs is available to this process); affinity unchanged')


def test_a_thread_that_ended_meanwhile_is_skipped() -> None:
    system = FakeScheduling(gone=(102,))
    report = apply(ProcessPolicy(frozenset({0}), 1), system)
    assert set(system.affinity) == set(system.policy) == {101, 103}
    assert report == 'CPU affinity 0 on 2 threads; SCHED_FIFO priority 1 on 2 threads'


def test_an_os_without_the_calls_is_reported_not_raised() -> None:
    report = apply(ProcessPolicy(frozenset({0}), 5), SimpleNamespace())
    assert report == (f'cpu_affinity 0 not applied: not supported on {sys.platform}; '
                      f'realtime_priority 5 not applied: not supported on {sys.platform}')


# --- applying it for real, on a child process ----------------------------------------------
@pytest.fixture
def child() -> Iterator[int]:
    """A Python process with two threads, both blocked reading stdin; its pid once both exist
    (it says so on stdout)."""
    code = ('import sys, threading\n'
            'threading.Thread(target=sys.stdin.read, daemon=True).start()\n'
            'print("ready", flush=True)\n'
            'sys.stdin.read()\n')
    process = subprocess.Popen([sys.executable, '-c', code], stdin=subprocess.PIPE,
                               stdout=subprocess.PIPE, text=True)
    try:
        assert process.stdout.readline() == 'ready\n'
        yield process.pid
    finally:
        process.stdin.close()
        process.wait(10)


def _cpus_allowed(tid: int) -> frozenset[int]:
    return frozenset(os.sched_getaffinity(tid))


def test_affinity_is_set_on_every_thread_of_a_real_process(child: int) -> None:
    tids = thread_ids(child)
    assert len(tids) >= 2 and child in tids
    one = min(os.sched_getaffinity(0))
    report = apply_process_policy(ProcessPolicy(frozenset({one}), 0), pid=child)
    assert report == f'CPU affinity {one} on {len(tids)} threads; normal scheduling ' \
                     '(realtime_priority 0)'          # len(tids) >= 2: plural
    assert all(_cpus_allowed(tid) == {one} for tid in tids)


def test_sched_fifo_is_applied_or_refused_as_reported(child: int) -> None:
    tids = thread_ids(child)
    report = apply_process_policy(ProcessPolicy(None, 1), pid=child)
    policies = {os.sched_getscheduler(tid) for tid in tids}
    if report == f'SCHED_FIFO priority 1 on {len(tids)} threads':
        assert policies == {os.SCHED_FIFO}
    else:                          # a container without CAP_SYS_NICE
        assert report.startswith('realtime_priority 1 not applied (EPERM')
        assert policies == {os.SCHED_OTHER}
