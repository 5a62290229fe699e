"""Test support: many short runs of the node entry points without paying their imports each time.

A start-up refusal costs a node process about 1.2 s on this machine, nearly all of it importing
rclpy, numpy, scipy and the suite. `ForkServer` starts ONE fresh interpreter (never forked from
a test process, which may have initialised rclpy) that imports the entry points' modules once
and then forks a child per request. The child runs the entry point as its console script does
(the package's `main`, i.e. auv_ros.entry.run_lazily), with the request's argv and environment
and its file descriptors 1 and 2 (Python's and rcl's C logging alike) written to a file, and
exits with main's return value. What a fork cannot show (the console script's own wrapper, the
imports' effect on start-up) is left to the tests that start real processes beside it.

Protocol: one JSON request per line on the server's stdin ({id, package, argv, env, output}),
one JSON answer per finished child on its stdout ({id, code}; code None when the child ran
past the timeout and was killed). At most `parallel` children run at once."""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

_SERVER = r'''
import importlib, json, os, signal, sys, time
packages, parallel, timeout = json.loads(sys.argv[1])
for package in packages:                       # the imports every child would repeat
    importlib.import_module(package)
    importlib.import_module(package + '.node')
protocol = os.fdopen(os.dup(1), 'w')
requests = [json.loads(line) for line in sys.stdin]
running = {}                                   # pid -> (id, deadline)

def start(request):
    sys.stdout.flush(); sys.stderr.flush(); protocol.flush()
    pid = os.fork()
    if pid:
        running[pid] = (request['id'], time.monotonic() + timeout)
        return
    code = 1
    try:
        out = os.open(request['output'], os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        null = os.open(os.devnull, os.O_RDONLY)
        os.dup2(null, 0); os.dup2(out, 1); os.dup2(out, 2)
        os.environ.clear(); os.environ.update(request['env'])
        sys.argv = list(request['argv'])
        code = importlib.import_module(request['package']).main()
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else 1
    except BaseException:
        import traceback; traceback.print_exc()
    finally:
        sys.stdout.flush(); sys.stderr.flush()
        os._exit(code if isinstance(code, int) else 1)

def answer(pid, code):
    ident, _ = running.pop(pid)
    protocol.write(json.dumps({'id': ident, 'code': code}) + '\n'); protocol.flush()

while requests or running:
    while requests and len(running) < parallel:
        start(requests.pop(0))
    pid, status = os.waitpid(-1, os.WNOHANG)
    if pid:
        killed = pid in running and running[pid][1] == float('inf')
        answer(pid, None if killed else os.waitstatus_to_exitcode(status))
        continue
    now = time.monotonic()
    for pid, (ident, deadline) in list(running.items()):
        if now > deadline:
            os.kill(pid, signal.SIGKILL)
            running[pid] = (ident, float('inf'))
    time.sleep(0.005)
'''


@dataclass(frozen=True)
class Request:
    """One run: the package whose `main` is the console script (e.g. 'auv_sim_node'), the
    argv it sees (argv[0] the script's path), and its whole environment."""

    package: str
    argv: Sequence[str]
    env: Mapping[str, str]


@dataclass(frozen=True)
class Result:
    code: int | None              # None: killed after the timeout
    output: str                   # fds 1 and 2, interleaved


def run_forked(requests: Mapping[str, Request], parallel: int = 2,
               timeout: float = 120.0) -> dict[str, Result]:
    """Every request run once by a fork server, `parallel` at a time; by request name."""
    packages = sorted({request.package for request in requests.values()})
    with tempfile.TemporaryDirectory(prefix='forkserver_') as directory:
        outputs = {name: str(Path(directory) / f'{index}.log')
                   for index, name in enumerate(requests)}
        lines = ''.join(json.dumps({'id': name, 'package': request.package,
                                    'argv': list(request.argv), 'env': dict(request.env),
                                    'output': outputs[name]}) + '\n'
                        for name, request in requests.items())
        server = subprocess.run([sys.executable, '-c', _SERVER,
                                 json.dumps([packages, parallel, timeout])],
                                input=lines, stdout=subprocess.PIPE, text=True, check=True,
                                timeout=timeout * (len(requests) + 1))
        codes = {answer['id']: answer['code']
                 for answer in map(json.loads, server.stdout.splitlines())}
        return {name: Result(codes[name], Path(outputs[name]).read_text(errors='replace'))
                for name in requests}
