"""Where the suite's `config/` directory is, in one place (ROS-free).

Searched in order: `config/` beside the packages (the source tree, or a colcon
--symlink-install whose packages are symlinks into it), then `share/auv_diving_control/config`
under every prefix the package module lies under (a colcon install without symlinks puts the
packages in `<prefix>/lib/python3.X/site-packages/`), under this interpreter's prefix (a pip
install) and under each AMENT_PREFIX_PATH entry (a sourced colcon install). Vehicle profiles
(auv_model.profiles), the params files (auv_tools.run) and the Fast DDS profile
(auv_ros.ros_main) are all found through it."""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Mapping

PACKAGE = 'auv_diving_control'         # the ament package name (ros_ws/, package.xml)


def config_dirs(module: str | Path = __file__,
                env: Mapping[str, str] | None = None) -> list[Path]:
    """The candidate config/ directories for a module of the suite at `module` (default: this
    one), in search order (module docstring); they need not exist."""
    env = os.environ if env is None else env
    here = Path(module).resolve().parent
    prefixes = [*here.parents, Path(sys.prefix),
                *(Path(p) for p in env.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p)]
    candidates = [here.parent / 'config', *(p / 'share' / PACKAGE / 'config' for p in prefixes)]
    return list(dict.fromkeys(candidates))


def find_config(name: str, module: str | Path = __file__,
                env: Mapping[str, str] | None = None) -> Path | None:
    """config/<name> in the first of config_dirs() that has it as a file, else None."""
    return next((d / name for d in config_dirs(module, env) if (d / name).is_file()), None)
