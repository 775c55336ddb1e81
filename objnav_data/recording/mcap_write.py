"""A lean MCAP writer for episode files: chunked, indexed, with a summary section.

Records follow the MCAP spec (mcap.dev/spec). It exists for the recorder's hot path: the
`mcap` library's writer copies every payload about six times through its record builders,
which for 150 kB camera frames costs more than rendering them. Here an uncompressed chunk is
handed to the kernel as a list of buffers (`os.writev`), so a frame is copied once. Chunks are
cut only by `flush()`, which also makes them durable against a crash. Every chunk carries the CRC
of its records and the data section its CRC (read once: the second comes from the first, see
`crc`), so readers with CRC checks on see any damage. Files are checked in the tests with the
`mcap` library's readers (CRC validation on) and `rerun mcap info`.
"""

from __future__ import annotations

import os
import struct
import threading
from collections import defaultdict

from objnav_data.recording.crc import crc32, crc32_combine

MAGIC = b"\x89MCAP0\r\n"
_U16, _U32, _U64 = struct.Struct("<H"), struct.Struct("<I"), struct.Struct("<Q")
_REC = struct.Struct("<BQ")  # opcode, content length
_MSG = struct.Struct("<BQHIQQ")  # Message record header: opcode, length, channel, sequence, log, publish
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
_IOV_MAX = 512  # buffers per writev call (the system limit is at least 1024)
# zstd level 1: on rendered frames faster than zstd's default level 3 at 224x224 (medians 270-287
# against 369-388 us a step, three runs) and level with it at 64x64 (41-48 against 42-57), for chunks
# 1% and 5% larger (bench/record_speed.py, "zstd levels"): the writer thread has the least time to spare
ZSTD_LEVEL = 1
_SCRATCH = threading.local()  # per thread: its zstd compressor, kept across files (episodes)
OP_MESSAGE_INDEX, OP_CHUNK_INDEX, OP_STATISTICS, OP_SUMMARY_OFFSET, OP_DATA_END = 0x07, 0x08, 0x0B, 0x0E, 0x0F


def _str(s: str) -> bytes:
    b = s.encode()
    return _U32.pack(len(b)) + b


def _bytes(b: bytes) -> bytes:
    return _U32.pack(len(b)) + b


def _record(op: int, content: bytes) -> bytes:
    return _REC.pack(op, len(content)) + content


class McapWriter:
    """`register_schema`, `register_channel`, `add_message`, `flush`, `finish` on an unbuffered
    binary file, in the caller's thread (the recorder's writer thread, when it has one: ISA-L's CRC,
    zstd, lz4 and `writev` release the GIL)."""

    def __init__(self, file, compression: str = "", profile: str = "", library: str = "objnav") -> None:
        if compression not in ("", "zstd", "lz4"):
            raise ValueError(f"unsupported compression {compression!r}")
        self._f = file
        self._fd = file.fileno() if file is not None else None
        self.compression = compression
        # what the next chunk holds, and records not written yet
        self._pending: list = [MAGIC, _record(OP_HEADER, _str(profile) + _str(library))]
        self._schemas: list[bytes] = []  # schema records, repeated in the summary
        self._channels: list[bytes] = []
        self._chunk_parts: list = []
        self._chunk_size = 0
        self._chunk_start = self._chunk_end = None
        self._chunk_index: dict[int, list[tuple[int, int]]] = defaultdict(list)
        self._counts: dict[int, int] = defaultdict(int)
        # what is written
        self._offset = 0
        self._data_crc = 0  # CRC-32 of every byte written so far, until the data end
        self._chunk_indexes: list[bytes] = []
        self._start_time = self._end_time = None
        self.bytes_written = 0

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        sid = len(self._schemas) + 1
        rec = _record(OP_SCHEMA, _U16.pack(sid) + _str(name) + _str(encoding) + _bytes(data))
        self._schemas.append(rec)
        self._in_chunk(rec)
        return sid

    def registered(self) -> tuple[tuple[bytes, ...], tuple[bytes, ...]]:
        """The schema and channel records registered so far, for another file's `add_records`."""
        return tuple(self._schemas), tuple(self._channels)

    def add_records(self, schemas: tuple[bytes, ...], channels: tuple[bytes, ...]) -> None:
        """Schema and channel records made by another writer's `register_*` (`registered()`: ids 1,
        2, ... in order), for a file that registers the same ones first: they cost nothing to make again."""
        if self._schemas or self._channels:
            raise ValueError("add_records before any schema or channel is registered")
        self._schemas, self._channels = list(schemas), list(channels)
        for rec in (*schemas, *channels):
            self._in_chunk(rec)

    def _in_chunk(self, rec: bytes) -> None:
        """A schema or channel record into the next chunk, ahead of the messages that use it, as the
        mcap library's writer puts them: compressed with them and covered by the chunk's CRC. A
        short episode's file carries ~9 kB of schemas in its data section (and again, as it must be,
        uncompressed in its summary): zstd makes that ~2 kB."""
        self._chunk_parts.append(rec)
        self._chunk_size += len(rec)

    def register_channel(self, topic: str, message_encoding: str, schema_id: int) -> int:
        cid = len(self._channels) + 1
        rec = _record(OP_CHANNEL, _U16.pack(cid) + _U16.pack(schema_id) + _str(topic) + _str(message_encoding)
                      + _U32.pack(0))
        self._channels.append(rec)
        self._in_chunk(rec)
        return cid

    def add_message(self, channel_id: int, log_time: int, data, publish_time: int, sequence: int = 0) -> None:
        """Queue a message in the current chunk; `data` is any bytes-like object or a tuple of them
        (its parts in order), not copied here (nor changed by the caller until the chunk is written)."""
        if type(data) is tuple:
            n = sum(map(len, data))
        else:
            n, data = len(data), (data,)
        parts = self._chunk_parts
        parts.append(_MSG.pack(OP_MESSAGE, 22 + n, channel_id, sequence, log_time, publish_time))
        parts += data
        self._chunk_index[channel_id].append((log_time, self._chunk_size))
        self._chunk_size += _MSG.size + n
        self._counts[channel_id] += 1
        if self._chunk_start is None:
            self._chunk_start = self._chunk_end = log_time
        elif log_time < self._chunk_start:
            self._chunk_start = log_time
        elif log_time > self._chunk_end:
            self._chunk_end = log_time

    def flush(self) -> None:
        """Close the current chunk and hand it, with the records before it, to be written."""
        pending, self._pending = self._pending, []
        chunk = None
        if self._chunk_parts:
            chunk = (self._chunk_parts, self._chunk_size, self._chunk_index, self._chunk_start, self._chunk_end)
            self._chunk_parts, self._chunk_size = [], 0
            self._chunk_start = self._chunk_end = None
            self._chunk_index = defaultdict(list)
        if pending or chunk:
            self._write_chunk(pending, chunk)

    def finish(self) -> None:
        """Last chunk, data end, summary section, footer."""
        self.flush()
        counts = b"".join(_U16.pack(c) + _U64.pack(n) for c, n in sorted(self._counts.items()))
        self._write_summary(counts, sum(self._counts.values()))

    # ----- bytes to the file -----
    def _write(self, parts: list, crc: bool = True) -> None:
        """Write `parts` in order; `crc=False` when the caller has added them to the data CRC itself."""
        if crc:
            for p in parts:
                self._data_crc = crc32(p, self._data_crc)
        for k in range(0, len(parts), _IOV_MAX):
            group = parts[k:k + _IOV_MAX]
            left = sum(len(p) for p in group)
            self._offset += left
            while left:  # writev may write less than asked
                n = os.writev(self._fd, group)
                left -= n
                if left:
                    group = _advance(group, n)

    def _write_chunk(self, pending: list, chunk) -> None:
        if chunk is None:
            self._write(pending)
            return
        parts, uncompressed, chunk_index, t0, t1 = chunk
        has_messages = t0 is not None  # else schemas and channels alone: its times are 0, as MCAP has them
        t0, t1 = (t0, t1) if has_messages else (0, 0)
        if self.compression:
            raw = b"".join(parts)
            chunk_crc = crc32(raw)
            if self.compression == "zstd":
                body = [_zstd().compress(raw)]
            else:
                import lz4.frame

                body = [lz4.frame.compress(raw)]
            compressed = len(body[0])
        else:
            body, compressed = parts, uncompressed
            chunk_crc = 0
            for p in body:  # each frame byte is read once for both CRCs
                chunk_crc = crc32(p, chunk_crc)
        for p in pending:
            self._data_crc = crc32(p, self._data_crc)
        fields = (_U64.pack(t0) + _U64.pack(t1) + _U64.pack(uncompressed)
                  + _U32.pack(chunk_crc) + _str(self.compression) + _U64.pack(compressed))
        chunk_start = self._offset + sum(len(p) for p in pending)
        chunk_head = _REC.pack(OP_CHUNK, len(fields) + compressed) + fields
        indexes, offsets = [], {}
        pos = chunk_start + len(chunk_head) + compressed
        for cid, entries in chunk_index.items():
            items = b"".join(_U64.pack(t) + _U64.pack(o) for t, o in entries)
            rec = _record(OP_MESSAGE_INDEX, _U16.pack(cid) + _U32.pack(len(items)) + items)
            offsets[cid] = pos
            pos += len(rec)
            indexes.append(rec)
        if self.compression:
            crc = crc32(chunk_head, self._data_crc)
            for p in body:
                crc = crc32(p, crc)
        else:
            crc = crc32_combine(crc32(chunk_head, self._data_crc), chunk_crc, uncompressed)
        for rec in indexes:
            crc = crc32(rec, crc)
        self._data_crc = crc
        self._write([*pending, chunk_head, *body, *indexes], crc=False)
        chunk_length = len(chunk_head) + compressed
        index_map = b"".join(_U16.pack(c) + _U64.pack(o) for c, o in offsets.items())
        self._chunk_indexes.append(_record(OP_CHUNK_INDEX, (
            _U64.pack(t0) + _U64.pack(t1) + _U64.pack(chunk_start)
            + _U64.pack(chunk_length) + _U32.pack(len(index_map)) + index_map
            + _U64.pack(pos - chunk_start - chunk_length) + _str(self.compression) + _U64.pack(compressed)
            + _U64.pack(uncompressed))))
        if has_messages:
            self._start_time = t0 if self._start_time is None else min(self._start_time, t0)
            self._end_time = t1 if self._end_time is None else max(self._end_time, t1)

    def _write_summary(self, counts: bytes, n_messages: int) -> None:
        self._write([_record(OP_DATA_END, _U32.pack(self._data_crc))], crc=False)
        summary_start = self._offset
        stats = _record(OP_STATISTICS, (
            _U64.pack(n_messages) + _U16.pack(len(self._schemas)) + _U32.pack(len(self._channels))
            + _U32.pack(0) + _U32.pack(0) + _U32.pack(len(self._chunk_indexes))
            + _U64.pack(self._start_time or 0) + _U64.pack(self._end_time or 0) + _U32.pack(len(counts))
            + counts))
        groups = [(OP_SCHEMA, self._schemas), (OP_CHANNEL, self._channels), (OP_STATISTICS, [stats]),
                  (OP_CHUNK_INDEX, self._chunk_indexes)]
        parts, offsets, pos = [], [], summary_start
        for op, records in groups:
            if records:
                size = sum(len(r) for r in records)
                offsets.append(_record(OP_SUMMARY_OFFSET, struct.pack("<BQQ", op, pos, size)))
                parts += records
                pos += size
        summary_offset_start = pos
        parts += offsets
        footer_head = _REC.pack(OP_FOOTER, 20) + _U64.pack(summary_start) + _U64.pack(summary_offset_start)
        crc = crc32(b"".join(parts) + footer_head)
        parts.append(footer_head + _U32.pack(crc))
        parts.append(MAGIC)
        self._write(parts, crc=False)
        self.bytes_written = self._offset


def _zstd():
    """This thread's zstd compressor, made once: ~15 us each, which every episode's file paid before."""
    compressor = getattr(_SCRATCH, "zstd", None)
    if compressor is None:
        import zstandard

        compressor = _SCRATCH.zstd = zstandard.ZstdCompressor(level=ZSTD_LEVEL)
    return compressor


def _advance(parts: list, n: int) -> list:
    """The buffers left after the first `n` bytes were written."""
    out = []
    for p in parts:
        if n >= len(p):
            n -= len(p)
            continue
        out.append(memoryview(p)[n:] if n else p)
        n = 0
    return out
