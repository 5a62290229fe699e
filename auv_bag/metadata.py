"""rosbag2 metadata.yaml (version 9) and the QoS profile YAML rosbag2 stores per topic.

A metadata.yaml is read with limits (`auv_model.profiles.read_yaml_file`: at most
METADATA_MAX_BYTES, UTF-8, at most METADATA_MAX_DEPTH levels of nesting, counted on libyaml's
events before a document is built) and its structure checked; anything else is a
MetadataError that names the file and says how to rebuild it."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import yaml

from auv_model.profiles import read_yaml_file

# metadata.yaml of a 30 s thesis run: 3 kB; a split bag lists each file (~150 bytes each).
METADATA_MAX_BYTES = 16 << 20
METADATA_MAX_DEPTH = 32             # rosbag2 writes 6 (topics -> qos profiles -> durations)
VERSION = 9
STORAGE = 'mcap'
ROS_DISTRO = 'jazzy'
METADATA_FILE = 'metadata.yaml'
# rmw's "infinite" duration as rosbag2 writes it (RMW_DURATION_INFINITE).
INFINITE = {'sec': 9223372036, 'nsec': 854775807}


def _duration(nanoseconds: int) -> dict:
    if nanoseconds <= 0 or nanoseconds >= 9223372036854775807:
        return dict(INFINITE) if nanoseconds else {'sec': 0, 'nsec': 0}
    return {'sec': nanoseconds // 1_000_000_000, 'nsec': nanoseconds % 1_000_000_000}


def qos_to_dict(qos) -> dict:
    """An rclpy QoSProfile as one entry of rosbag2's `offered_qos_profiles` (string enums)."""
    return {
        'history': qos.history.name.lower(),
        'depth': int(qos.depth),
        'reliability': qos.reliability.name.lower(),
        'durability': qos.durability.name.lower(),
        'deadline': _duration(qos.deadline.nanoseconds),
        'lifespan': _duration(qos.lifespan.nanoseconds),
        'liveliness': qos.liveliness.name.lower(),
        'liveliness_lease_duration': _duration(qos.liveliness_lease_duration.nanoseconds),
        'avoid_ros_namespace_conventions': bool(qos.avoid_ros_namespace_conventions),
    }


def qos_yaml(profiles: list[dict]) -> str:
    """The channel metadata string `offered_qos_profiles` (a YAML list)."""
    return yaml.safe_dump(profiles, sort_keys=False, default_flow_style=False)


@dataclass
class TopicRecord:
    name: str
    type: str
    offered_qos_profiles: list[dict] = field(default_factory=list)
    type_description_hash: str = ''
    message_count: int = 0


@dataclass
class FileRecord:
    path: str
    starting_time: int = 0
    duration: int = 0
    message_count: int = 0


@dataclass
class BagMetadata:
    topics: list[TopicRecord] = field(default_factory=list)
    files: list[FileRecord] = field(default_factory=list)
    custom_data: dict = field(default_factory=dict)

    @property
    def message_count(self) -> int:
        return sum(f.message_count for f in self.files)

    @property
    def starting_time(self) -> int:
        starts = [f.starting_time for f in self.files if f.message_count]
        return min(starts) if starts else 0

    @property
    def duration(self) -> int:
        ends = [f.starting_time + f.duration for f in self.files if f.message_count]
        return max(ends) - self.starting_time if ends else 0

    def to_dict(self) -> dict:
        return {'rosbag2_bagfile_information': {
            'version': VERSION,
            'storage_identifier': STORAGE,
            'duration': {'nanoseconds': self.duration},
            'starting_time': {'nanoseconds_since_epoch': self.starting_time},
            'message_count': self.message_count,
            'topics_with_message_count': [
                {'topic_metadata': {'name': t.name, 'type': t.type,
                                    'serialization_format': 'cdr',
                                    'offered_qos_profiles': t.offered_qos_profiles,
                                    'type_description_hash': t.type_description_hash},
                 'message_count': t.message_count} for t in self.topics],
            # MCAP chunk compression is inside the storage plugin: rosbag2 leaves these empty.
            'compression_format': '',
            'compression_mode': '',
            'relative_file_paths': [f.path for f in self.files],
            'files': [{'path': f.path,
                       'starting_time': {'nanoseconds_since_epoch': f.starting_time},
                       'duration': {'nanoseconds': f.duration},
                       'message_count': f.message_count} for f in self.files],
            'custom_data': dict(self.custom_data),
            'ros_distro': ROS_DISTRO,
        }}

    def to_yaml(self) -> str:
        return yaml.safe_dump(self.to_dict(), sort_keys=False, default_flow_style=False)

    def write(self, directory: Path) -> Path:
        """Write metadata.yaml atomically (a temporary file, then a rename)."""
        path = Path(directory) / METADATA_FILE
        temporary = path.with_suffix('.yaml.tmp')
        temporary.write_text(self.to_yaml())
        temporary.replace(path)
        return path


class MetadataError(ValueError):
    """A bag's metadata.yaml that cannot be read or is not rosbag2 metadata."""


def read_metadata(directory: Path) -> dict:
    """The `rosbag2_bagfile_information` map of a bag directory's metadata.yaml;
    MetadataError (naming the file, saying that `auv_bag reindex` rebuilds it) when the file
    is unreadable, too large, binary, nested too deep, not YAML, or not a mapping
    `rosbag2_bagfile_information: {...}` with an integer message_count."""
    path = Path(directory) / METADATA_FILE
    rebuild = f'`auv_bag reindex {directory}` rebuilds it from the .mcap files'
    try:
        data = read_yaml_file(path, 'bag metadata file', METADATA_MAX_BYTES,
                              METADATA_MAX_DEPTH)
    except ValueError as exc:
        raise MetadataError(f'{exc}; {rebuild}') from exc
    info = data.get('rosbag2_bagfile_information') if isinstance(data, dict) else None
    if not isinstance(info, dict):
        raise MetadataError(f'{path}: not rosbag2 metadata (a mapping '
                            f'`rosbag2_bagfile_information: {{version: {VERSION}, ...}}`); '
                            f'{rebuild}')
    count = info.get('message_count', 0)
    if isinstance(count, bool) or not isinstance(count, int):
        raise MetadataError(f'{path}: message_count is not an integer; {rebuild}')
    return info
