"""`info` and `reindex` over a bag directory or a bare .mcap file."""

from __future__ import annotations

import datetime
import re
from dataclasses import dataclass, field
from pathlib import Path

from auv_bag.metadata import (METADATA_FILE, METADATA_MAX_DEPTH, BagMetadata, FileRecord,
                              MetadataError, TopicRecord, read_metadata)
from auv_model.profiles import parse_yaml_text
from auv_bag.scan import ScanError, ScanResult, scan


@dataclass
class BagContents:
    path: Path
    files: list[ScanResult] = field(default_factory=list)
    metadata: dict | None = None
    notes: list[str] = field(default_factory=list)


def mcap_files(path: Path) -> list[Path]:
    """The bag's .mcap files: a bare file, or a directory's NAME_<i>.mcap in index order."""
    path = Path(path)
    if path.is_file():
        return [path]
    if not path.is_dir():
        raise FileNotFoundError(f'{path} does not exist')

    def index(p: Path) -> tuple[int, str]:
        match = re.search(r'_(\d+)\.mcap$', p.name)
        return (int(match.group(1)) if match else -1, p.name)
    files = sorted(path.glob('*.mcap'), key=index)
    if not files:
        raise FileNotFoundError(f'{path} holds no .mcap file')
    return files


def load(path: str | Path) -> BagContents:
    """What `info` shows of a bag: its files scanned (salvaging truncated ones) and its
    metadata.yaml; a missing metadata.yaml is a note, an unusable one a MetadataError (read
    with limits by `read_metadata`; `auv_bag reindex` rebuilds it)."""
    path = Path(path)
    contents = BagContents(path)
    if path.is_dir():
        if (path / METADATA_FILE).exists():
            contents.metadata = read_metadata(path)
        else:
            contents.notes.append(f'no {METADATA_FILE} (the writer did not close the bag); '
                                  '`auv_bag reindex` rebuilds it')
    for file in mcap_files(path):
        contents.files.append(scan(file))
    if contents.metadata is not None:
        listed = contents.metadata.get('message_count')
        found = sum(f.message_count for f in contents.files)
        if listed != found:
            contents.notes.append(f'{METADATA_FILE} lists {listed} messages, the files hold '
                                  f'{found}')
    return contents


def _time(ns: int) -> str:
    moment = datetime.datetime.fromtimestamp(ns // 1_000_000_000, datetime.timezone.utc)
    seconds, fraction = divmod(ns, 1_000_000_000)
    return f'{moment:%b %d %Y %H:%M:%S}.{fraction:09d} ({seconds}.{fraction:09d})'


def _topics(files: list[ScanResult]) -> dict[str, tuple[str, str, int]]:
    """topic -> (type, serialization format, count) over the files."""
    topics: dict[str, list] = {}
    for result in files:
        for channel_id, count in result.counts.items():
            channel = result.channels.get(channel_id)
            if channel is None:
                key, type_name, encoding = f'<channel {channel_id}>', '<lost>', '?'
            else:
                schema = result.schemas.get(channel.schema_id)
                key, encoding = channel.topic, channel.message_encoding
                type_name = schema.name if schema else '<lost>'
            entry = topics.setdefault(key, [type_name, encoding, 0])
            entry[2] += count
        for channel in result.channels.values():
            if channel.topic not in topics:
                schema = result.schemas.get(channel.schema_id)
                topics[channel.topic] = [schema.name if schema else '<lost>',
                                         channel.message_encoding, 0]
    return {k: tuple(v) for k, v in topics.items()}


def info_text(contents: BagContents) -> str:
    files = contents.files
    starts = [f.start for f in files if f.start is not None]
    ends = [f.end for f in files if f.end is not None]
    count = sum(f.message_count for f in files)
    size = sum(f.size for f in files)
    compressions = sorted(set().union(*(f.compressions for f in files))) or ['none']
    lines = [f'Files:             {", ".join(f.path.name for f in files)}',
             f'Bag size:          {size / 1024 / 1024:.1f} MiB ({size} bytes)',
             'Storage id:        mcap',
             f'ROS Distro:        {(contents.metadata or {}).get("ros_distro", "unknown")}',
             f'Profile:           {", ".join(sorted({f.profile for f in files})) or "none"}',
             f'Compression:       {", ".join(compressions)} (MCAP chunks)']
    if starts:
        duration = max(ends) - min(starts)
        lines += [f'Duration:          {duration // 1_000_000_000}.'
                  f'{duration % 1_000_000_000:09d}s',
                  f'Start:             {_time(min(starts))}',
                  f'End:               {_time(max(ends))}']
    lines.append(f'Messages:          {count}')
    topics = _topics(files)
    prefix = 'Topic information: '
    for index, (topic, (type_name, encoding, topic_count)) in enumerate(topics.items()):
        lines.append(f'{prefix if index == 0 else " " * len(prefix)}Topic: {topic} | '
                     f'Type: {type_name} | Count: {topic_count} | '
                     f'Serialization Format: {encoding}')
    problems = [(f.path.name, p) for f in files for p in f.problems]
    incomplete = [f.path.name for f in files if not f.complete]
    if problems or incomplete or contents.notes:
        lines.append('Salvage:')
        lines += [f'  {note}' for note in contents.notes]
        lines += [f'  {name}: {problem}' for name, problem in problems]
        lines += [f'  {name}: read linearly; {f.chunks} complete chunk(s), '
                  f'{f.message_count} messages recovered'
                  for f in files if not f.complete for name in [f.path.name]]
    return '\n'.join(lines)


def reindex(path: str | Path) -> BagMetadata:
    """Rebuild a bag directory's metadata.yaml from its .mcap files (what they still hold)."""
    path = Path(path)
    if not path.is_dir():
        raise NotADirectoryError(f'{path} is not a bag directory')
    metadata = BagMetadata()
    topics: dict[str, TopicRecord] = {}
    for result in (scan(f) for f in mcap_files(path)):
        metadata.files.append(FileRecord(
            result.path.name, result.start or 0,
            (result.end - result.start) if result.start is not None else 0,
            result.message_count))
        for channel in result.channels.values():
            if channel.topic in topics:
                continue
            schema = result.schemas.get(channel.schema_id)
            try:
                qos = parse_yaml_text(channel.metadata.get('offered_qos_profiles', ''),
                                      f'{result.path.name} channel {channel.topic}',
                                      'QoS profile list', METADATA_MAX_DEPTH)
            except ValueError:             # a hostile or damaged channel record: no QoS
                qos = []
            if not isinstance(qos, list):
                qos = []
            topics[channel.topic] = TopicRecord(channel.topic, schema.name if schema else '',
                                                qos, channel.metadata.get('topic_type_hash', ''))
            metadata.topics.append(topics[channel.topic])
        for topic, count in result.topic_counts().items():
            if topic in topics:
                topics[topic].message_count += count
    metadata.write(path)
    return metadata


__all__ = ['BagContents', 'MetadataError', 'ScanError', 'info_text', 'load', 'mcap_files',
           'reindex']
