"""Message definitions as rosbag2 stores them: the `ros2msg` schema text (the type's .msg file
followed by each dependency once, after an 80-character '=' line and `MSG: pkg/Type`), and the
type description hash (RIHS01) that rosidl generated beside the .msg file."""

from __future__ import annotations

import importlib
import json
import os
import re
import sys
from functools import lru_cache
from pathlib import Path

from ament_index_python import (RESOURCE_INDEX_SUBFOLDER, PackageNotFoundError,
                                get_package_share_directory)
from ament_index_python.constants import AMENT_PREFIX_PATH_ENV_VAR

PRIMITIVES = {'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
              'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring'}
DELIMITER = '=' * 80

# The suite's topics (relative names resolve in the recorder's namespace) and their types.
SUITE_TOPICS: dict[str, str] = {
    'depth': 'geometry_msgs/msg/PointStamped',
    'depth_pose': 'geometry_msgs/msg/PoseWithCovarianceStamped',    # depth with its variance
    'imu': 'sensor_msgs/msg/Imu',
    'ground_truth': 'nav_msgs/msg/Odometry',
    'stern_plane': 'sensor_msgs/msg/JointState',
    'stern_plane_cmd': 'sensor_msgs/msg/JointState',
    'state_estimate': 'nav_msgs/msg/Odometry',
    'depth_setpoint': 'geometry_msgs/msg/PointStamped',
    '/parameter_events': 'rcl_interfaces/msg/ParameterEvent',
    '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
    '/clock': 'rosgraph_msgs/msg/Clock',
}
# Types whose first field is a std_msgs/Header (its stamp is the message's publish time).
HEADER_FIRST = {'geometry_msgs/msg/PointStamped', 'sensor_msgs/msg/Imu', 'nav_msgs/msg/Odometry',
                'sensor_msgs/msg/JointState', 'diagnostic_msgs/msg/DiagnosticArray',
                'geometry_msgs/msg/PoseWithCovarianceStamped'}


class DefinitionError(LookupError):
    """A type's .msg file or type description cannot be found."""


def message_class(type_name: str):
    """The rclpy message class of 'pkg/msg/Type'."""
    package, _, name = type_name.split('/')
    return getattr(importlib.import_module(f'{package}.msg'), name)


def _share_dirs(package: str) -> list[Path]:
    """Candidate share/<package> directories, found through the ament resource index
    (ament_index_python): first in the prefixes of AMENT_PREFIX_PATH, when it is set (a sourced
    ROS install or colcon workspace); then in sys.prefix and sys.base_prefix, because the PyPI
    ROS wheels install share/<package> and share/ament_index into the venv's prefix without
    setting AMENT_PREFIX_PATH. ament_index_python only searches that variable, and setting it
    would change the environment of the whole process (and of every child it starts), so the
    fallback checks the same index marker (share/ament_index/resource_index/packages/<package>)
    in those prefixes itself."""
    candidates = []
    if os.environ.get(AMENT_PREFIX_PATH_ENV_VAR):
        try:
            candidates.append(Path(get_package_share_directory(package, print_warning=False)))
        except (PackageNotFoundError, ValueError):
            pass
    for prefix in dict.fromkeys((sys.prefix, sys.base_prefix)):
        if (Path(prefix) / RESOURCE_INDEX_SUBFOLDER / 'packages' / package).is_file():
            candidates.append(Path(prefix) / 'share' / package)
    return [c for c in dict.fromkeys(candidates) if c.is_dir()]


def _interface_file(type_name: str, suffix: str) -> Path:
    package, kind, name = type_name.split('/')
    for share in _share_dirs(package):
        path = share / kind / f'{name}{suffix}'
        if path.is_file():
            return path
    raise DefinitionError(f'no {kind}/{name}{suffix} found for package {package}')


@lru_cache(maxsize=None)
def msg_text(type_name: str) -> str:
    return _interface_file(type_name, '.msg').read_text()


def _dependencies(type_name: str, text: str) -> list[str]:
    """Non-primitive field types of a .msg text, as 'pkg/msg/Type', in order of appearance."""
    package = type_name.split('/')[0]
    found = []
    for line in text.splitlines():
        line = line.split('#', 1)[0].strip()
        if not line:
            continue
        field_type = line.split()[0]
        if '=' in line.split(None, 1)[-1] and re.match(r'^\S+\s+[A-Z0-9_]+\s*=', line):
            continue                                  # a constant
        base = re.sub(r'\[.*\]$', '', field_type)
        base = re.sub(r'<=\d+$', '', base)
        if base in PRIMITIVES:
            continue
        if '/' in base:
            parts = base.split('/')
            dep = f'{parts[0]}/msg/{parts[-1]}'
        elif base == 'Header':
            dep = 'std_msgs/msg/Header'
        else:
            dep = f'{package}/msg/{base}'
        if dep not in found:
            found.append(dep)
    return found


@lru_cache(maxsize=None)
def schema_text(type_name: str) -> str:
    """The complete `ros2msg` definition of a type, as rosbag2 writes it into MCAP schemas."""
    root = msg_text(type_name)
    seen: list[str] = []
    pending = _dependencies(type_name, root)
    while pending:
        dep = pending.pop(0)
        if dep in seen:
            continue
        seen.append(dep)
        pending += [d for d in _dependencies(dep, msg_text(dep)) if d not in seen]
    parts = [root.rstrip('\n')]
    for dep in seen:
        package, _, name = dep.split('/')
        parts.append(f'{DELIMITER}\nMSG: {package}/{name}\n{msg_text(dep).rstrip(chr(10))}')
    return '\n'.join(parts) + '\n'


@lru_cache(maxsize=None)
def type_hash(type_name: str) -> str:
    """The RIHS01 type description hash from rosidl's generated <Type>.json, or '' if absent."""
    try:
        data = json.loads(_interface_file(type_name, '.json').read_text())
    except (DefinitionError, ValueError):
        return ''
    for entry in data.get('type_hashes', []):
        if entry.get('type_name') == type_name:
            return entry.get('hash_string', '')
    return ''
