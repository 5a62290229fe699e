"""A linear, salvaging MCAP reader: walks the records from the start, decodes every complete
chunk (checking its CRC), and stops at the first incomplete or unreadable record, saying what
was lost. Works on files without a summary or footer (a killed writer) and never seeks to the
end, so it also reads files the seeking readers refuse."""

from __future__ import annotations

import struct
import zlib
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

MAGIC = b'\x89MCAP0\r\n'
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x01, 0x02, 0x03, 0x04, \
    0x05, 0x06
OP_METADATA, OP_DATA_END = 0x0C, 0x0F
KNOWN_OPCODES = set(range(0x01, 0x10))


class ScanError(Exception):
    """The file is not an MCAP file at all."""


@dataclass
class Channel:
    id: int
    topic: str
    schema_id: int
    message_encoding: str
    metadata: dict


@dataclass
class Schema:
    id: int
    name: str
    encoding: str
    data: bytes


@dataclass
class Message:
    channel_id: int
    sequence: int
    log_time: int
    publish_time: int
    data: bytes


@dataclass
class ScanResult:
    path: Path
    size: int = 0
    profile: str = ''
    library: str = ''
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    counts: Counter = field(default_factory=Counter)
    start: int | None = None
    end: int | None = None
    compressions: set[str] = field(default_factory=set)
    chunks: int = 0
    complete: bool = False              # footer and closing magic found
    problems: list[str] = field(default_factory=list)
    metadata: dict[str, dict] = field(default_factory=dict)

    @property
    def message_count(self) -> int:
        return sum(self.counts.values())

    def topic_counts(self) -> dict[str, int]:
        out: Counter = Counter()
        for channel_id, count in self.counts.items():
            channel = self.channels.get(channel_id)
            out[channel.topic if channel else f'<channel {channel_id}: definition lost>'] += count
        return dict(out)


class _Buffer:
    """A read cursor over data[offset:end] (one record), without copying it."""

    def __init__(self, data: bytes, offset: int = 0, end: int | None = None) -> None:
        self.data = data
        self.offset = offset
        self.end = len(data) if end is None else end

    def take(self, n: int) -> bytes:
        if self.offset + n > self.end:
            raise ValueError('record shorter than its fields')
        chunk = self.data[self.offset:self.offset + n]
        self.offset += n
        return chunk

    def u16(self) -> int:
        return struct.unpack('<H', self.take(2))[0]

    def u32(self) -> int:
        return struct.unpack('<I', self.take(4))[0]

    def u64(self) -> int:
        return struct.unpack('<Q', self.take(8))[0]

    def string(self) -> str:
        return self.take(self.u32()).decode('utf-8')

    def string_map(self) -> dict:
        end = self.offset + self.u32()
        result = {}
        while self.offset < end:
            key = self.string()
            result[key] = self.string()
        return result


def _decompress(compression: str, data: bytes, size: int) -> bytes:
    if compression == '':
        return data
    if compression == 'zstd':
        import zstandard
        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == 'lz4':
        import lz4.frame
        return lz4.frame.decompress(data)
    raise ValueError(f'unsupported chunk compression {compression!r}')


def iter_records(data: bytes, start: int, end: int) -> Iterator[tuple[int, int, int, int]]:
    """(offset, opcode, body start, body end) of the complete records in data[start:end];
    stops (without raising) at an incomplete record."""
    offset = start
    while offset + 9 <= end:
        opcode = data[offset]
        length = struct.unpack_from('<Q', data, offset + 1)[0]
        body = offset + 9
        if body + length > end:
            return
        yield offset, opcode, body, body + length
        offset = body + length


class _Scanner:
    def __init__(self, path: Path, keep_messages: bool) -> None:
        self.result = ScanResult(Path(path))
        self.keep = keep_messages
        self.messages: list[Message] = []

    def _inner(self, opcode: int, body: _Buffer) -> None:
        result = self.result
        if opcode == OP_SCHEMA:
            schema = Schema(body.u16(), body.string(), body.string(), body.take(body.u32()))
            result.schemas[schema.id] = schema
        elif opcode == OP_CHANNEL:
            channel_id, schema_id = body.u16(), body.u16()
            topic, encoding = body.string(), body.string()
            result.channels[channel_id] = Channel(channel_id, topic, schema_id, encoding,
                                                  body.string_map())
        elif opcode == OP_MESSAGE:
            channel_id, sequence = body.u16(), body.u32()
            log_time, publish_time = body.u64(), body.u64()
            result.counts[channel_id] += 1
            result.start = log_time if result.start is None else min(result.start, log_time)
            result.end = log_time if result.end is None else max(result.end, log_time)
            if self.keep:
                self.messages.append(Message(channel_id, sequence, log_time, publish_time,
                                             body.data[body.offset:body.end]))

    def _chunk(self, offset: int, body: _Buffer) -> None:
        start_time, end_time, size = body.u64(), body.u64(), body.u64()
        crc, compression = body.u32(), body.string()
        records = body.take(body.u64())
        try:
            plain = _decompress(compression, records, size)
            if crc and zlib.crc32(plain) != crc:
                raise ValueError('CRC mismatch')
        except Exception as exc:
            self.result.problems.append(
                f'chunk at byte {offset} is corrupt ({exc}); its messages logged from '
                f'{start_time} to {end_time} ns are lost')
            return
        self.result.compressions.add(compression or 'none')
        self.result.chunks += 1
        for _, opcode, begin, finish in iter_records(plain, 0, len(plain)):
            self._inner(opcode, _Buffer(plain, begin, finish))

    def scan(self) -> ScanResult:
        result = self.result
        data = result.path.read_bytes()
        result.size = len(data)
        if not data.startswith(MAGIC):
            raise ScanError(f'{result.path} is not an MCAP file (bad magic)')
        offset = stop = len(MAGIC)
        for offset, opcode, begin, finish in iter_records(data, offset, len(data)):
            stop = finish
            if opcode not in KNOWN_OPCODES:
                result.problems.append(
                    f'unreadable record (opcode 0x{opcode:02x}) at byte {offset}: the file is '
                    f'corrupt from there; {len(data) - offset} bytes not read')
                return result
            body = _Buffer(data, begin, finish)
            try:
                if opcode == OP_HEADER:
                    result.profile, result.library = body.string(), body.string()
                elif opcode == OP_CHUNK:
                    self._chunk(offset, body)
                elif opcode == OP_METADATA:
                    name = body.string()
                    result.metadata[name] = body.string_map()
                elif opcode == OP_FOOTER:
                    result.complete = data[finish:finish + len(MAGIC)] == MAGIC
                    return result
                else:
                    self._inner(opcode, body)
            except (ValueError, UnicodeDecodeError) as exc:
                result.problems.append(f'malformed record at byte {offset} ({exc})')
        self._report_truncation(data, stop)
        return result

    def _report_truncation(self, data: bytes, offset: int) -> None:
        """The walk ended at `offset` without a footer: say what the cut record was."""
        result = self.result
        lost = len(data) - offset
        what = 'no bytes of an unfinished record'
        if lost >= 9:
            opcode = data[offset]
            length = struct.unpack_from('<Q', data, offset + 1)[0]
            if opcode == OP_CHUNK and lost >= 9 + 16:
                start_time, end_time = struct.unpack_from('<QQ', data, offset + 9)
                what = (f'the last chunk is incomplete ({lost} of {9 + length} bytes at byte '
                        f'{offset}); its messages logged from {start_time} to {end_time} ns '
                        'are lost')
            else:
                what = (f'an incomplete record (opcode 0x{opcode:02x}, {lost} of {9 + length} '
                        f'bytes) at byte {offset} is lost')
        elif lost:
            what = f'{lost} trailing bytes of an unfinished record are lost'
        result.problems.append(
            f'file truncated after {result.message_count} messages (no footer, no summary); '
            f'{what}; anything the writer had not yet flushed is lost')


def scan(path: str | Path, keep_messages: bool = False) -> ScanResult:
    """Walk an MCAP file linearly; see ScanResult.problems for what could not be read."""
    return _Scanner(Path(path), keep_messages).scan()


def read_messages(path: str | Path) -> tuple[ScanResult, list[Message]]:
    """Every salvageable message of an MCAP file, in file order."""
    scanner = _Scanner(Path(path), keep_messages=True)
    return scanner.scan(), scanner.messages
