"""A linear, salvaging MCAP reader: mcap's non-seeking `StreamReader` walks the records from
the start, every complete chunk is decoded (its CRC checked) on its own, and the walk stops at
the first incomplete or unreadable record, saying what was lost. Works on files without a
summary or footer (a killed writer) and never seeks to the end, so it also reads files the
seeking readers refuse. One chunk at a time is in memory, whatever the size of the file.

What is hand-written here is only the reporting: each top-level record's 9-byte opcode and
length prefix is peeked at, to name the byte where a file is cut or corrupt, to keep a
malformed record from desynchronising the walk, and to refuse unknown opcodes (which the
StreamReader would skip) as corruption.

Cost against the hand-written walker this replaced (CPU time, best of 5, on the shared 2-core
machine), for the 0.75 MB bag of a 30 s thesis run (21.5k messages, 9 chunks): `auv_bag info`
150-200 -> 200-240 ms (mcap parses each message into a record object), peak memory of
`read_bag` plus one pass over its messages 12.8 -> 3.3 MiB (5.0 MiB, was 60 MiB, for a 3.9 MB
bag of 150k messages): memory no longer grows with the bag."""

from __future__ import annotations

import struct
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO, Iterator

from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile, InvalidMagic, McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import (MAGIC_SIZE, CRCValidationError, StreamReader, breakup_chunk,
                                read_magic)

KNOWN_OPCODES = frozenset(int(opcode) for opcode in Opcode)
COMPRESSIONS = ('', 'zstd', 'lz4')          # what mcap's breakup_chunk decompresses
# Indexes and summary records: nothing the salvage reports. Parsing the message indexes alone
# took a fifth of the scan of a 0.75 MB thesis bag, so they are stepped over, not read.
_SKIPPED = frozenset({Opcode.MESSAGE_INDEX, Opcode.CHUNK_INDEX, Opcode.ATTACHMENT,
                      Opcode.ATTACHMENT_INDEX, Opcode.STATISTICS, Opcode.METADATA_INDEX,
                      Opcode.SUMMARY_OFFSET, Opcode.DATA_END})
_PREFIX = struct.Struct('<BQ')              # a record's opcode and body length
_CHUNK_TIMES = struct.Struct('<QQ')         # a chunk body's first fields: message start, end
# What a record that cannot be parsed raises from the StreamReader (or from breakup_chunk).
_UNREADABLE = (McapError, struct.error, ValueError, UnicodeDecodeError)


class ScanError(Exception):
    """The file is not an MCAP file at all."""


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
    # The earliest log_time of each unit `iter_chunks` yields (a readable chunk holding
    # messages, or a message outside chunks), in file order: one int per chunk.
    unit_starts: list[int] = field(default_factory=list)

    @property
    def message_count(self) -> int:
        return sum(self.counts.values())

    def topic_counts(self) -> dict[str, int]:
        out: Counter = Counter()
        for channel_id, count in self.counts.items():
            channel = self.channels.get(channel_id)
            out[channel.topic if channel else f'<channel {channel_id}: definition lost>'] += count
        return dict(out)


def _prefix(handle: BinaryIO, offset: int, size: int) -> tuple[int, int] | None:
    """(opcode, body length) of the record at `offset`, or None if fewer than 9 bytes are
    left; the read position is left at `offset`."""
    if size - offset < _PREFIX.size:
        return None
    handle.seek(offset)
    opcode, length = _PREFIX.unpack(handle.read(_PREFIX.size))
    handle.seek(offset)
    return opcode, length


class _Walk:
    """One pass over `result.path`; fills `result` and yields the messages of each unit."""

    def __init__(self, result: ScanResult) -> None:
        self.result = result

    def _unit(self, records: list) -> list[Message]:
        """Schemas and channels (top level or from a chunk) into the result; the messages
        counted and returned (a unit, if there are any)."""
        result = self.result
        messages = []
        for record in records:
            if isinstance(record, Message):
                messages.append(record)
            elif isinstance(record, Schema):
                result.schemas[record.id] = record
            elif isinstance(record, Channel):
                result.channels[record.id] = record
        if messages:
            result.counts.update(m.channel_id for m in messages)
            first = min(m.log_time for m in messages)
            last = max(m.log_time for m in messages)
            result.start = first if result.start is None else min(result.start, first)
            result.end = last if result.end is None else max(result.end, last)
            result.unit_starts.append(first)
        return messages

    def _chunk(self, offset: int, chunk: Chunk) -> list[Message]:
        try:
            if chunk.compression not in COMPRESSIONS:   # mcap would take it for uncompressed
                raise ValueError(f'unsupported chunk compression {chunk.compression!r}')
            records = breakup_chunk(chunk, validate_crc=True)
        except Exception as exc:            # bad compression or CRC: only this chunk is lost
            reason = 'CRC mismatch' if isinstance(exc, CRCValidationError) else exc
            self.result.problems.append(
                f'chunk at byte {offset} is corrupt ({reason}); its messages logged from '
                f'{chunk.message_start_time} to {chunk.message_end_time} ns are lost')
            return []
        self.result.compressions.add(chunk.compression or 'none')
        self.result.chunks += 1
        return self._unit(records)

    def units(self) -> Iterator[list[Message]]:
        result = self.result
        result.size = result.path.stat().st_size
        with open(result.path, 'rb') as handle:
            try:
                read_magic(ReadDataStream(handle))
            except (InvalidMagic, EndOfFile, struct.error) as exc:
                raise ScanError(f'{result.path} is not an MCAP file (bad magic)') from exc
            offset = MAGIC_SIZE
            records = None
            while True:
                prefix = _prefix(handle, offset, result.size)
                if prefix is None or offset + _PREFIX.size + prefix[1] > result.size:
                    self._report_truncation(handle, offset)
                    return
                opcode, length = prefix
                end = offset + _PREFIX.size + length
                if opcode not in KNOWN_OPCODES:
                    result.problems.append(
                        f'unreadable record (opcode 0x{opcode:02x}) at byte {offset}: the file '
                        f'is corrupt from there; {result.size - offset} bytes not read')
                    return
                if opcode in _SKIPPED:
                    records = None              # not parsed; a fresh reader resumes after it
                    offset = end
                    continue
                if records is None:
                    # The magic is checked above. emit_chunks: each chunk is decoded by
                    # _chunk, so a corrupt one loses only itself (decoded inside the reader, it
                    # would end the walk). No stream CRCs: the data-section CRC fails the whole
                    # file for one bad chunk. The record's length is checked against the size.
                    records = StreamReader(handle, skip_magic=True, emit_chunks=True,
                                           record_size_limit=None).records
                try:
                    record, error = next(records), None
                except _UNREADABLE as exc:
                    record, error = None, str(exc)
                if handle.tell() > end:       # its fields claim more bytes than the record has
                    error = 'record shorter than its fields'
                if error is not None:
                    result.problems.append(f'malformed record at byte {offset} ({error})')
                    records = None              # a fresh reader resumes at the next record
                    offset = end
                    continue
                if isinstance(record, Header):
                    result.profile, result.library = record.profile, record.library
                elif isinstance(record, Chunk):
                    messages = self._chunk(offset, record)
                    if messages:
                        yield messages
                elif isinstance(record, Metadata):
                    result.metadata[record.name] = dict(record.metadata)
                elif isinstance(record, Footer):
                    try:                    # the reader checks the closing magic
                        next(records, None)
                        result.complete = True
                    except _UNREADABLE:
                        result.complete = False
                    return
                else:
                    messages = self._unit([record])
                    if messages:
                        yield messages
                offset = end

    def _report_truncation(self, handle: BinaryIO, offset: int) -> None:
        """The walk ended at `offset` without a footer: say what the cut record was."""
        result = self.result
        lost = result.size - offset
        what = 'no bytes of an unfinished record'
        if lost >= _PREFIX.size:
            opcode, length = _prefix(handle, offset, result.size)
            if opcode == Opcode.CHUNK and lost >= _PREFIX.size + _CHUNK_TIMES.size:
                handle.seek(offset + _PREFIX.size)
                start_time, end_time = _CHUNK_TIMES.unpack(handle.read(_CHUNK_TIMES.size))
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


def iter_chunks(result: ScanResult) -> Iterator[list[Message]]:
    """The messages of each readable unit of `result.path` (a chunk, or a message outside
    chunks), in file order; fills `result` as it goes (complete once exhausted). Raises
    ScanError (on the first step) if the file is not MCAP."""
    return _Walk(result).units()


def iter_messages(result: ScanResult) -> Iterator[Message]:
    """Every salvageable message of `result.path`, in file order, streamed chunk by chunk."""
    for messages in iter_chunks(result):
        yield from messages


def scan(path: str | Path) -> ScanResult:
    """Walk an MCAP file linearly; see ScanResult.problems for what could not be read."""
    result = ScanResult(Path(path))
    for _ in iter_chunks(result):
        pass
    return result


def read_messages(path: str | Path) -> tuple[ScanResult, list[Message]]:
    """Every salvageable message of an MCAP file, in file order, all in memory (iter_messages
    streams them instead)."""
    result = ScanResult(Path(path))
    messages = list(iter_messages(result))
    return result, messages


__all__ = ['Channel', 'Message', 'Schema', 'ScanError', 'ScanResult', 'iter_chunks',
           'iter_messages', 'read_messages', 'scan']
