"""The console scripts start through auv_ros.entry.run_lazily: a Ctrl-C or SIGTERM while a
program imports rclpy, numpy, scipy and casadi (1-4 s) ends it with one line, never with a
KeyboardInterrupt traceback (issue 9: a traceback at Ctrl-C is a bug)."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from auv_ros.entry import INTERRUPTED, INTERRUPTED_WHILE_STARTING, run_lazily

BIN = Path(sys.executable).parent


def _module(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, name: str, body: str) -> str:
    (tmp_path / f'{name}.py').write_text(body)
    monkeypatch.syspath_prepend(str(tmp_path))
    return name


def test_an_interrupted_import_is_one_line_and_exit_0(tmp_path, monkeypatch, capsys) -> None:
    name = _module(tmp_path, monkeypatch, 'interrupted_on_import', 'raise KeyboardInterrupt\n')
    assert run_lazily(name) == INTERRUPTED_WHILE_STARTING == 0
    assert capsys.readouterr().err == f'{name}: interrupted while starting\n'


def test_an_interrupt_inside_a_c_extensions_import_is_one_line_and_exit_0(
        tmp_path, monkeypatch, capsys) -> None:
    """A stop while a C extension initialises comes out as an ImportError caused by the
    KeyboardInterrupt (seen once in `make test`: rclpy's _rclpy_pybind11 "initialization
    failed", a traceback); any other ImportError still propagates."""
    name = _module(tmp_path, monkeypatch, 'interrupted_in_extension',
                   'try:\n    raise KeyboardInterrupt\nexcept KeyboardInterrupt as exc:\n'
                   '    raise ImportError("initialization failed") from exc\n')
    assert run_lazily(name) == INTERRUPTED_WHILE_STARTING
    assert capsys.readouterr().err == f'{name}: interrupted while starting\n'
    broken = _module(tmp_path, monkeypatch, 'broken_import', 'import no_such_module_here\n')
    with pytest.raises(ImportError):
        run_lazily(broken)


def test_a_stop_an_extension_turns_into_its_own_import_error_is_one_line_and_exit_0(
        tmp_path, monkeypatch, capsys) -> None:
    """A SIGTERM during numpy's import of datetime came out as "PyCapsule_Import could not
    import module datetime", an ImportError without the KeyboardInterrupt in its chain (seen
    in `make test` on a loaded machine): the stop was asked for, so it is one line too. The
    same ImportError without a signal still propagates."""
    body = ('import os, signal\ntry:\n    os.kill(os.getpid(), signal.SIGTERM)\n'
            'except KeyboardInterrupt:\n'
            '    raise ImportError("could not import module datetime") from None\n')
    name = _module(tmp_path, monkeypatch, 'stopped_in_extension', body)
    assert run_lazily(name) == INTERRUPTED_WHILE_STARTING
    assert capsys.readouterr().err == f'{name}: interrupted while starting\n'
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL       # restored
    unasked = _module(tmp_path, monkeypatch, 'unasked_import_error',
                      'raise ImportError("could not import module datetime")\n')
    with pytest.raises(ImportError):
        run_lazily(unasked)


def test_an_interrupt_the_program_lets_out_is_one_line_and_exit_130(
        tmp_path, monkeypatch, capsys) -> None:
    name = _module(tmp_path, monkeypatch, 'interrupted_in_main',
                   'def main():\n    raise KeyboardInterrupt\n')
    assert run_lazily(name) == INTERRUPTED == 130
    assert capsys.readouterr().err == f'{name}: interrupted\n'


def test_the_function_runs_and_its_exit_code_is_returned(tmp_path, monkeypatch) -> None:
    name = _module(tmp_path, monkeypatch, 'returns_3', 'def main():\n    return 3\n')
    assert run_lazily(name) == 3
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL       # restored


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_a_node_stopped_while_it_starts_exits_0_without_a_traceback(sig, tmp_path) -> None:
    """Signalled once numpy's library is mapped into the process: inside the lazy import of
    the node module (numpy is imported only there, auv_ros.entry; the controller's imports
    take about 3 s here), or, on a faster machine, in its spin, which stops cleanly too. A
    fixed 0.3 s delay signalled the interpreter before it ran any of the suite's code on a
    loaded machine (measured beside a campaign: a fatal error in `site`, or SIGTERM's
    default action), which no program can handle."""
    process = subprocess.Popen(
        [str(BIN / 'auv_controller_node')], cwd=tmp_path, stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT, text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))   # as a terminal's
    maps = Path(f'/proc/{process.pid}/maps')
    deadline = time.monotonic() + 60.0
    while time.monotonic() < deadline and process.poll() is None \
            and 'numpy' not in maps.read_text(errors='replace'):
        time.sleep(0.005)
    process.send_signal(sig)
    output, _ = process.communicate(timeout=60)
    assert process.returncode == 0, output
    assert 'Traceback' not in output and 'KeyboardInterrupt' not in output, output
