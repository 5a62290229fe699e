"""Create the project's virtual environment with pip in it, also where Debian's python3 has no
`ensurepip` (the python3-venv package is missing): then the system's pip, if there is one,
installs pip into the new environment.

    python3 tools/make_venv.py .venv
"""

from __future__ import annotations

import os
import subprocess
import sys
import venv
from pathlib import Path


def has_ensurepip() -> bool:
    if os.environ.get('AUV_VENV_NO_ENSUREPIP'):        # to exercise the fallback
        return False
    try:
        import ensurepip  # noqa: F401
    except ImportError:
        return False
    return True


def main(target: str) -> int:
    if not (3, 10) <= sys.version_info[:2] <= (3, 13):
        print(f'python {sys.version.split()[0]}: the ROS 2 Jazzy wheels need Python 3.10-3.13 '
              '(make PYTHON=python3.12 ...)', file=sys.stderr)
        return 1
    path = Path(target)
    if has_ensurepip():
        venv.EnvBuilder(with_pip=True, clear=True).create(path)
        return 0
    venv.EnvBuilder(with_pip=False, clear=True).create(path)
    python = path / 'bin' / 'python'
    system_pip = subprocess.run([sys.executable, '-m', 'pip', '--version'],
                                capture_output=True).returncode == 0
    if system_pip and subprocess.run(
            [sys.executable, '-m', 'pip', '--python', str(python), 'install', '--quiet',
             'pip==25.3']).returncode == 0:
        return 0
    print('this python3 has neither ensurepip nor pip: install one of the Debian packages '
          f'python3-venv or python3-pip, or python{sys.version_info[0]}.'
          f'{sys.version_info[1]}-venv, then run make again', file=sys.stderr)
    return 1


if __name__ == '__main__':
    raise SystemExit(main(sys.argv[1] if len(sys.argv) > 1 else '.venv'))
