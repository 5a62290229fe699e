"""A rosbag2-layout MCAP bag writer: NAME/NAME_<i>.mcap (split by size or duration) and
NAME/metadata.yaml at close. No ROS dependency: topics arrive with their type and QoS."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from mcap.writer import CompressionType, Writer

from auv_bag import __version__
from auv_bag.definitions import schema_text, type_hash
from auv_bag.metadata import BagMetadata, FileRecord, TopicRecord, qos_yaml

COMPRESSIONS = {'zstd': CompressionType.ZSTD, 'none': CompressionType.NONE}
DEFAULT_CHUNK_SIZE = 768 * 1024          # the MCAP C++ writer's default, which rosbag2 uses
LIBRARY = f'auv_bag {__version__} (rosbag2-compatible, mcap python)'


class BagError(Exception):
    """A bag cannot be created, written or read."""


class _WriteThrough:
    """An unbuffered binary sink: every chunk the MCAP writer completes reaches the OS at once,
    so a killed recorder leaves every complete chunk on disk."""

    def __init__(self, path: Path) -> None:
        self._file = open(path, 'xb', buffering=0)

    def write(self, data) -> int:
        view = memoryview(data)
        while view:
            view = view[self._file.write(view):]
        return len(data)

    def tell(self) -> int:
        return self._file.tell()

    def flush(self) -> None:
        pass

    def close(self) -> None:
        self._file.close()


def check_output(path: Path) -> Path:
    """Refuse an existing path or a parent that is missing or not writable."""
    path = Path(path)
    if path.exists() or path.is_symlink():
        raise BagError(f'output {path} already exists; refusing to overwrite it')
    parent = path.resolve().parent
    if not parent.is_dir():
        raise BagError(f'cannot create {path}: directory {parent} does not exist')
    if not os.access(parent, os.W_OK | os.X_OK):
        raise BagError(f'cannot create {path}: directory {parent} is not writable')
    return path


@dataclass
class _Channel:
    topic: TopicRecord
    schema_name: str
    metadata: dict


class BagWriter:
    """Writes messages (CDR bytes) to a bag directory; `close()` writes metadata.yaml."""

    def __init__(self, path: Path, compression: str = 'zstd', chunk_size: int = DEFAULT_CHUNK_SIZE,
                 max_bag_size: int = 0, max_bag_duration: float = 0.0) -> None:
        if compression not in COMPRESSIONS:
            raise BagError(f'unknown compression {compression!r}; use one of {list(COMPRESSIONS)}')
        self.path = check_output(path)
        self.name = self.path.name
        self.compression = compression
        self.chunk_size = int(chunk_size)
        self.max_bag_size = int(max_bag_size)
        self.max_bag_duration_ns = int(max_bag_duration * 1e9)
        self.metadata = BagMetadata()
        self._channels: dict[str, _Channel] = {}
        self._writer: Writer | None = None
        self._stream: _WriteThrough | None = None
        self._file: FileRecord | None = None
        self._ids: dict[str, int] = {}
        self._schema_ids: dict[str, int] = {}
        self._end = 0
        self.closed = False
        self.path.mkdir()
        self._open_file()

    # files
    def _open_file(self) -> None:
        index = len(self.metadata.files)
        relative = f'{self.name}_{index}.mcap'
        self._stream = _WriteThrough(self.path / relative)
        self._writer = Writer(self._stream, chunk_size=self.chunk_size,
                              compression=COMPRESSIONS[self.compression])
        self._writer.start(profile='ros2', library=LIBRARY)
        self._file = FileRecord(relative)
        self.metadata.files.append(self._file)
        self._ids = {}
        self._schema_ids = {}
        self._end = 0

    def _close_file(self) -> None:
        self._writer.add_metadata('rosbag2', {'serialized_metadata': self.metadata.to_yaml()})
        self._writer.finish()
        self._stream.close()
        self._writer = None

    # topics
    def add_topic(self, name: str, type_name: str, qos_profiles: list[dict]) -> None:
        """Declare a topic (idempotent); its channel is written with its first message."""
        if name in self._channels:
            return
        record = TopicRecord(name, type_name, qos_profiles, type_hash(type_name))
        self.metadata.topics.append(record)
        self._channels[name] = _Channel(record, type_name, {
            'offered_qos_profiles': qos_yaml(qos_profiles),
            'topic_type_hash': record.type_description_hash})

    def _channel_id(self, name: str) -> int:
        if name not in self._ids:
            channel = self._channels[name]
            schema = channel.schema_name
            if schema not in self._schema_ids:
                self._schema_ids[schema] = self._writer.register_schema(
                    schema, 'ros2msg', schema_text(schema).encode())
            self._ids[name] = self._writer.register_channel(
                name, 'cdr', self._schema_ids[schema], channel.metadata)
        return self._ids[name]

    # messages
    def _needs_split(self, log_time: int) -> bool:
        if not self._file.message_count:
            return False
        if self.max_bag_size and self._stream.tell() >= self.max_bag_size:
            return True
        return bool(self.max_bag_duration_ns
                    and log_time - self._file.starting_time >= self.max_bag_duration_ns)

    def write(self, topic: str, data: bytes, log_time: int, publish_time: int) -> None:
        if self.closed:
            raise BagError('bag is closed')
        if self._needs_split(log_time):
            self._close_file()
            self._open_file()
        channel_id = self._channel_id(topic)
        self._writer.add_message(channel_id, log_time, bytes(data), publish_time)
        record = self._file
        if record.message_count == 0 or log_time < record.starting_time:
            record.starting_time = log_time
        self._end = max(self._end, log_time)
        record.duration = self._end - record.starting_time
        record.message_count += 1
        self._channels[topic].topic.message_count += 1

    def close(self) -> BagMetadata:
        """Finish the current file and write metadata.yaml (idempotent)."""
        if not self.closed:
            self.closed = True
            self._close_file()
            self.metadata.write(self.path)
        return self.metadata
