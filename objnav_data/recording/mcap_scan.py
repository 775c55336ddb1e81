"""A fast, read-only scan of the messages of an MCAP file that checks its integrity as it goes.

It follows the MCAP spec's record layout (opcode, u64 length, fields) over the memory-mapped
file and yields message payloads as zero-copy memoryviews, chunk by chunk. Every chunk is
checked against its CRC before any of its messages is yielded, message indexes against their
chunk, the data section and summary against theirs; what does not check out is a `Problem`
(record kind, byte offset, what) and is skipped, and the scan goes on at the next intact chunk.
A file cut short (a kill mid-write) ends the scan at its last whole record, and is told apart from
damage in the middle: a cut record is consistent as far as it goes and nothing intact follows it.
Everything else about MCAP (writing summaries, seeking) is left to the `mcap` library; this exists
because its pure-Python record parsing costs about 20 microseconds a message, which caps replay reads.
"""

from __future__ import annotations

import mmap
import struct
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

from objnav_data.recording.crc import crc32, crc32_combine

MAGIC = b"\x89MCAP0\r\n"
OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x02, 0x03, 0x04, 0x05, 0x06
OP_MESSAGE_INDEX, OP_DATA_END = 0x07, 0x0F
RECORD_NAMES = {0x01: "Header", 0x02: "Footer", 0x03: "Schema", 0x04: "Channel", 0x05: "Message", 0x06: "Chunk",
                0x07: "MessageIndex", 0x08: "ChunkIndex", 0x09: "Attachment", 0x0A: "AttachmentIndex",
                0x0B: "Statistics", 0x0C: "Metadata", 0x0D: "MetadataIndex", 0x0E: "SummaryOffset",
                0x0F: "DataEnd"}
COMPRESSIONS = (b"", b"zstd", b"lz4")
MAX_CHUNK = 1 << 32  # uncompressed chunk bytes beyond this are damage, not data (bounds allocation)
_U16, _U32, _U64 = struct.Struct("<H"), struct.Struct("<I"), struct.Struct("<Q")
_MSG_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_CHUNK_FIXED = struct.Struct("<QQQI")  # start time, end time, uncompressed size, uncompressed crc
_FOOTER = struct.Struct("<BQQQI")  # opcode, length (20), summary start, summary offset start, summary crc
_DATA_END_SIZE = 9 + 4


def _raw_image_numbers() -> tuple[int, int, int, int]:
    from foxglove_schemas_protobuf.RawImage_pb2 import RawImage

    f = RawImage.DESCRIPTOR.fields_by_name
    return f["width"].number, f["height"].number, f["encoding"].number, f["data"].number


RAW_WIDTH, RAW_HEIGHT, RAW_ENCODING, RAW_DATA = _raw_image_numbers()


class NotMcap(ValueError):
    pass


@dataclass(frozen=True)
class Problem:
    """Something in a file that is not as written: `damaged` (skipped; intact records go on being
    read) or `cut` (the file ends early, as a kill leaves it)."""

    kind: str  # damaged | cut
    record: str  # the record kind (Chunk, MessageIndex, DataEnd, summary, ...)
    offset: int  # byte offset of the record in the file
    detail: str

    def line(self) -> str:
        return f"{self.record} at byte {self.offset}: {self.detail}"


def _string(buf, pos: int) -> tuple[str, int]:
    n = _U32.unpack_from(buf, pos)[0]
    return bytes(buf[pos + 4:pos + 4 + n]).decode(), pos + 4 + n


def _decompress(compression: str, data, size: int) -> bytes | memoryview:
    if compression == "":
        return data
    if compression == "zstd":
        import zstandard

        return zstandard.ZstdDecompressor().decompress(bytes(data), max_output_size=size)
    import lz4.frame

    return lz4.frame.decompress(bytes(data))


class Scan:
    """The messages of one file (iterate once), then `problems` and `state`."""

    def __init__(self, buf: memoryview, find, check_crc: bool) -> None:
        self._buf, self._find, self.check_crc = buf, find, check_crc
        self.problems: list[Problem] = []
        self.data_end = False  # the DataEnd record was reached
        self.footer_ok = False  # footer and summary present and (with check_crc) matching their CRC
        self.chunks = 0
        self._schemas: dict[int, str] = {}
        self._channels: dict[int, tuple[str, str]] = {}
        self._expected_index: dict[int, list[tuple[int, int]]] | None = None  # of the chunk just read
        self._outside: list[tuple[str, int]] = []  # Header, Schema and Channel records of the data section
        self._limit = self._data_limit()
        self._summary_problem: Problem | None = None
        self._trusted = False  # schemas and channels come from a summary that checked out
        self._copies: dict[tuple[int, int], bytes] = {}  # their records there, by (opcode, id)
        if self._limit < len(buf):
            self._read_summary()

    @property
    def state(self) -> str:
        """complete (intact, with its summary and footer), damaged, or cut (ends early, nothing damaged)."""
        if any(p.kind == "damaged" for p in self.problems):
            return "damaged"
        return "complete" if self.data_end and self.footer_ok and not self.problems else "cut"

    def __iter__(self) -> Iterator[tuple[str, str, memoryview, int]]:
        return self._top()

    # ----- problems -----
    def _damage(self, offset: int, record: str, detail: str) -> None:
        self.problems.append(Problem("damaged", record, offset, detail))

    def _cut(self, offset: int, record: str, detail: str) -> None:
        self.problems.append(Problem("cut", record, offset, detail))

    # ----- the data section -----
    def _top(self) -> Iterator[tuple[str, str, memoryview, int]]:
        buf, end = self._buf, len(self._buf)
        crc = crc32(buf[:8]) if self.check_crc else None  # of the data section so far; None: unknown
        pos = 8
        while True:
            if pos + 9 > end:
                if self._limit < end:
                    self._damage(pos, "data section", "ends before its DataEnd record while the file has a footer")
                elif pos == end:
                    self._cut(pos, "file", "ends after a whole record, before the data end (cut short)")
                else:
                    self._cut(pos, "record", f"cut inside its opcode and length ({end - pos} bytes left)")
                return
            op, length = buf[pos], _U64.unpack_from(buf, pos + 1)[0]
            stop = pos + 9 + length
            name = RECORD_NAMES.get(op, f"record with opcode 0x{op:02x}")
            whole = op in RECORD_NAMES and stop <= min(end, self._limit + _DATA_END_SIZE)
            if whole and op == OP_CHUNK and not self._chunk_shape(pos, end):
                whole = False
            if not whole:
                nxt = self._resync(pos + 1, end)
                if nxt is None:
                    if op in RECORD_NAMES and stop > end and self._limit == end and self._torn_consistent(op, pos, end):
                        self._cut(pos, name, f"cut after {end - pos} of its {stop - pos} bytes (the file ends)")
                    else:
                        self._damage(pos, name, f"unreadable (length {length}); nothing intact follows")
                    return
                self._damage(pos, name, f"unreadable (length {length}); {nxt - pos} bytes skipped to the next "
                                        f"intact record at byte {nxt}")
                crc, pos = None, nxt
                continue
            if op == OP_CHUNK:
                ok, chunk_crc = yield from self._chunk(pos, stop)
                if crc is not None:
                    crc = self._chunk_data_crc(crc, pos, stop, chunk_crc) if ok else None
            else:
                if op == OP_DATA_END:
                    stored = _U32.unpack_from(buf, pos + 9)[0] if length >= 4 else 0
                    if crc is not None and stored != 0 and stored != crc:
                        suspects = [(k, o) for k, o in self._outside if k == "Header"] if self._trusted else []
                        where = ", ".join(f"{k} at byte {o}" for k, o in (suspects or self._outside)[:6])
                        self._damage(pos, "DataEnd", f"data section CRC mismatch (stored {stored:08x}, computed "
                                                     f"{crc:08x}) with every chunk intact: one of {where} is damaged")
                    self.data_end = True
                    self._summary(stop)
                    return
                if not self._outside_record(op, pos, stop):
                    crc = None
                elif crc is not None:
                    crc = crc32(buf[pos:stop], crc)
            pos = stop

    def _chunk(self, pos: int, stop: int):
        """Yield a chunk's messages once it checks out; returns (intact, the CRC of its records)."""
        buf = self._buf
        t0, t1, size, stored = _CHUNK_FIXED.unpack_from(buf, pos + 9)
        compression, p = _string(buf, pos + 9 + _CHUNK_FIXED.size)
        n = _U64.unpack_from(buf, p)[0]
        self._expected_index = None
        try:
            records = _decompress(compression, buf[p + 8:p + 8 + n], size)
        except Exception as exc:  # zstd and lz4 raise their own kinds
            self._damage(pos, "Chunk", f"does not decompress ({compression}: {exc})")
            return False, 0
        if len(records) != size:
            self._damage(pos, "Chunk", f"holds {len(records)} bytes, its header says {size}")
            return False, 0
        computed = 0
        if self.check_crc:
            computed = crc32(records)
            if stored != 0 and computed != stored:
                self._damage(pos, "Chunk", f"CRC mismatch (stored {stored:08x}, computed {computed:08x}); its "
                                           "messages are skipped")
                return False, computed
        inner = records if isinstance(records, memoryview) else memoryview(records)
        messages, q = [], 0
        expected: dict | None = {} if self.check_crc else None  # what its message indexes must say
        while q < size:  # parse all before yielding any: a chunk is read whole or not at all
            if q + 9 > size:
                self._damage(pos, "Chunk", f"a record inside it is cut at chunk offset {q}")
                return False, computed
            op, length = inner[q], _U64.unpack_from(inner, q + 1)[0]
            a, b = q + 9, q + 9 + length
            if b > size:
                self._damage(pos, "Chunk", f"a record inside it overruns the chunk at chunk offset {q}")
                return False, computed
            try:
                if op == OP_MESSAGE:
                    cid, _seq, log_time = _MSG_HEAD.unpack_from(inner, a)[:3]
                    messages.append((cid, a + _MSG_HEAD.size, b, log_time))
                    if expected is not None:
                        expected.setdefault(cid, []).append((log_time, q))
                elif op in (OP_SCHEMA, OP_CHANNEL):
                    self._register(inner, op, a)
            except (struct.error, UnicodeDecodeError):
                self._damage(pos, "Chunk", f"a {RECORD_NAMES.get(op, 'record')} inside it does not parse")
                return False, computed
            q = b
        self.chunks += 1
        self._expected_index = expected
        for cid, a, b, log_time in messages:
            topic, schema = self._channels.get(cid, ("", ""))
            yield topic, schema, inner[a:b], log_time
        return True, computed

    def _chunk_data_crc(self, crc: int, pos: int, stop: int, chunk_crc: int) -> int | None:
        """The data section CRC continued over a chunk record, reading an uncompressed one only once."""
        buf = self._buf
        stored = _CHUNK_FIXED.unpack_from(buf, pos + 9)[3]
        compression, p = _string(buf, pos + 9 + _CHUNK_FIXED.size)
        if compression or stored == 0:  # compressed: its bytes are few; no CRC: an old file, none to check
            return crc32(buf[pos:stop], crc) if stored else None
        head_end = p + 8
        return crc32_combine(crc32(buf[pos:head_end], crc), chunk_crc, stop - head_end)

    def _outside_record(self, op: int, pos: int, stop: int) -> bool:
        """A record of the data section outside the chunks; False when it is damaged."""
        buf, a = self._buf, pos + 9
        if op != OP_MESSAGE_INDEX:  # those are checked against their chunk; the rest only by the data CRC
            self._outside.append((RECORD_NAMES[op], pos))
        try:
            if op == OP_MESSAGE_INDEX:
                cid, n = _U16.unpack_from(buf, a)[0], _U32.unpack_from(buf, a + 2)[0]
                if a + 6 + n != stop or n % 16:
                    self._damage(pos, "MessageIndex", f"its entries ({n} bytes) do not fill the record")
                    return False
                if self._expected_index is not None:
                    entries = sorted(struct.iter_unpack("<QQ", buf[a + 6:stop]))
                    if entries != sorted(self._expected_index.get(cid, [])):
                        self._damage(pos, "MessageIndex", f"does not match its chunk (channel {cid})")
                        return False
            elif op in (OP_SCHEMA, OP_CHANNEL):
                self._register(buf, op, a)
                copy = self._copies.get((op, _U16.unpack_from(buf, a)[0]))
                if self._trusted and copy is not None and copy != bytes(buf[pos:stop]):
                    self._damage(pos, RECORD_NAMES[op], "differs from its copy in the summary section")
                    return False
            elif op == OP_MESSAGE:  # a message outside chunks (not written by objnav, allowed by MCAP)
                pass
        except (struct.error, UnicodeDecodeError):
            self._damage(pos, RECORD_NAMES[op], "does not parse")
            return False
        return True

    def _register(self, buf, op: int, a: int, trusted: bool = False) -> None:
        """Learn a schema or channel record (data-section ones only when no intact summary gave them)."""
        if self._trusted and not trusted:
            _string(buf, a + 2 if op == OP_SCHEMA else a + 4)  # still parsed: a damaged one raises
            return
        if op == OP_SCHEMA:
            self._schemas[_U16.unpack_from(buf, a)[0]] = _string(buf, a + 2)[0]
        else:
            cid, sid = _U16.unpack_from(buf, a)[0], _U16.unpack_from(buf, a + 2)[0]
            self._channels[cid] = (_string(buf, a + 4)[0], self._schemas.get(sid, ""))

    # ----- shapes, for telling records from noise -----
    def _chunk_shape(self, pos: int, end: int) -> bool:
        """Whether a whole, self-consistent chunk record starts at `pos`."""
        buf = self._buf
        fixed = pos + 9 + _CHUNK_FIXED.size
        if fixed + 4 > end:
            return False
        length = _U64.unpack_from(buf, pos + 1)[0]
        t0, t1, size, _ = _CHUNK_FIXED.unpack_from(buf, pos + 9)
        n = _U32.unpack_from(buf, fixed)[0]
        if n > 4 or fixed + 4 + n + 8 > end or t0 > t1 or size > MAX_CHUNK:
            return False
        compression = bytes(buf[fixed + 4:fixed + 4 + n])
        if compression not in COMPRESSIONS:
            return False
        body = _U64.unpack_from(buf, fixed + 4 + n)[0]
        stop = pos + 9 + length
        return fixed + 4 + n + 8 + body == stop <= end and (compression or body == size)

    def _torn_consistent(self, op: int, pos: int, end: int) -> bool:
        """Whether a record running past the file's end is consistent as far as it goes (a cut, not damage)."""
        buf, length = self._buf, _U64.unpack_from(self._buf, pos + 1)[0]
        if length > MAX_CHUNK:
            return False
        if op == OP_CHUNK:
            fixed = pos + 9 + _CHUNK_FIXED.size
            if fixed + 4 <= end:
                n = _U32.unpack_from(buf, fixed)[0]
                if n > 4:
                    return False
                if fixed + 4 + n + 8 <= end:
                    body = _U64.unpack_from(buf, fixed + 4 + n)[0]
                    compression = bytes(buf[fixed + 4:fixed + 4 + n])
                    return compression in COMPRESSIONS and fixed + 4 + n + 8 + body == pos + 9 + length
        elif op == OP_MESSAGE_INDEX and pos + 15 <= end:
            return _U32.unpack_from(buf, pos + 11)[0] + 6 == length
        return True

    def _resync(self, start: int, end: int) -> int | None:
        """The next intact-looking chunk after damage, else the DataEnd the footer points at."""
        p = start
        while True:
            p = self._find(b"\x06", p, end)
            if p < 0:
                break
            if self._chunk_shape(p, end):
                return p
            p += 1
        if start <= self._limit < end and self._buf[self._limit] == OP_DATA_END:
            return self._limit
        return None

    # ----- the summary section and footer -----
    def _data_limit(self) -> int:
        """Where the DataEnd record must start, by a footer that looks intact; else the file's end."""
        buf, end = self._buf, len(self._buf)
        f = end - 8 - _FOOTER.size
        if f < 8 or bytes(buf[end - 8:]) != MAGIC:
            return end
        op, length, summary_start, _, _ = _FOOTER.unpack_from(buf, f)
        if op != OP_FOOTER or length != 20 or not (8 + _DATA_END_SIZE <= summary_start <= f):
            return end
        return summary_start - _DATA_END_SIZE

    def _read_summary(self) -> None:
        """Check the summary section against the footer's CRC; when it holds, its schemas and
        channels are the ones messages are read by (they survive damage to the data section's)."""
        buf, end = self._buf, len(self._buf)
        f = end - 8 - _FOOTER.size
        _, _, summary_start, offsets_start, stored = _FOOTER.unpack_from(buf, f)
        if not summary_start <= (offsets_start or summary_start) <= f:
            self._summary_problem = Problem("damaged", "Footer", f, f"its summary offsets ({summary_start}, "
                                                                    f"{offsets_start}) are out of order")
            return
        if self.check_crc and stored != 0:
            computed = crc32(buf[summary_start:f + 25])
            if computed != stored:
                self._summary_problem = Problem("damaged", "summary", summary_start,
                                                f"summary CRC mismatch (stored {stored:08x}, computed {computed:08x})")
                return
        if not self.check_crc or stored == 0:
            return  # nothing proves the summary intact: read by the data section's records
        pos, schemas, channels = summary_start, {}, {}
        try:
            while pos + 9 <= f:
                op, length = buf[pos], _U64.unpack_from(buf, pos + 1)[0]
                if op in (OP_SCHEMA, OP_CHANNEL):
                    self._copies[(op, _U16.unpack_from(buf, pos + 9)[0])] = bytes(buf[pos:pos + 9 + length])
                if op == OP_SCHEMA:
                    schemas[_U16.unpack_from(buf, pos + 9)[0]] = _string(buf, pos + 11)[0]
                elif op == OP_CHANNEL:
                    cid, sid = _U16.unpack_from(buf, pos + 9)[0], _U16.unpack_from(buf, pos + 11)[0]
                    channels[cid] = (_string(buf, pos + 13)[0], sid)
                pos += 9 + length
        except (struct.error, UnicodeDecodeError):
            return
        self._schemas = schemas
        self._channels = {cid: (topic, schemas.get(sid, "")) for cid, (topic, sid) in channels.items()}
        self._trusted = True

    def _summary(self, after: int) -> None:
        """At the DataEnd: the summary and footer that follow it."""
        buf, end = self._buf, len(self._buf)
        f = end - 8 - _FOOTER.size
        if self._limit == end:
            if f >= after and bytes(buf[end - 8:]) == MAGIC and buf[f] == OP_FOOTER:
                self._damage(f, "Footer", "does not point at the summary section")
            else:
                self._cut(after, "summary", f"the summary section or footer is cut (the file ends at byte {end})")
            return
        if self._summary_problem is not None:
            self.problems.append(self._summary_problem)
            return
        summary_start = _FOOTER.unpack_from(buf, f)[2]
        if summary_start != after:
            self._damage(f, "Footer", f"points at byte {summary_start}, the summary starts at {after}")
            return
        self.footer_ok = True


@contextmanager
def scan(path: str | Path, check_crc: bool = True) -> Iterator[Scan]:
    """`with scan(path) as s: for topic, schema, payload, log_time_ns in s: ...`, then `s.problems`, `s.state`.

    The file is memory-mapped; payloads are zero-copy views, valid only inside the block (copy
    what you keep, and drop the views before leaving it). `check_crc=False` skips the CRCs
    (damage then shows only where the structure breaks).
    """
    with open(path, "rb") as f:
        size = f.seek(0, 2)
        if size < len(MAGIC):
            raise NotMcap(f"{size} bytes, too short for MCAP")
        mm = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
    buf = memoryview(mm)
    try:
        if bytes(buf[:8]) != MAGIC:
            raise NotMcap("no MCAP magic")
        yield Scan(buf, mm.find, check_crc)
    finally:
        try:
            buf.release()
            mm.close()
        except BufferError:  # a view escaped (an error mid-scan): the mapping closes when it is collected
            pass


def raw_image_fields(payload: memoryview) -> tuple[int, int, str, memoryview]:
    """(width, height, encoding, data) of a serialized foxglove.RawImage, the data without a copy."""
    pos, end = 0, len(payload)
    width = height = 0
    encoding = ""
    data = payload[0:0]
    while pos < end:
        key, pos = _varint(payload, pos)
        field, wire = key >> 3, key & 7
        if wire == 0:
            value, pos = _varint(payload, pos)
            if field == RAW_WIDTH:
                width = value
            elif field == RAW_HEIGHT:
                height = value
        elif wire == 2:
            n, pos = _varint(payload, pos)
            if field == RAW_ENCODING:
                encoding = bytes(payload[pos:pos + n]).decode()
            elif field == RAW_DATA:
                data = payload[pos:pos + n]
            pos += n
        elif wire == 5:  # fixed32: width, height and step in foxglove's schema
            value = _U32.unpack_from(payload, pos)[0]
            if field == RAW_WIDTH:
                width = value
            elif field == RAW_HEIGHT:
                height = value
            pos += 4
        elif wire == 1:
            pos += 8
        else:
            raise NotMcap(f"unexpected protobuf wire type {wire}")
    return width, height, encoding, data


def _varint(buf, pos: int) -> tuple[int, int]:
    shift = value = 0
    while True:
        byte = buf[pos]
        pos += 1
        value |= (byte & 0x7F) << shift
        if byte < 0x80:
            return value, pos
        shift += 7


def summary_crc_ok(f) -> bool:
    """Whether an open file's footer is intact and its summary section matches the footer's CRC
    (True for a CRC of 0, "not written"); the `mcap` library's seeking reader does not check it."""
    end = f.seek(0, 2)
    foot = end - 8 - _FOOTER.size
    if foot < 8:
        return False
    f.seek(foot)
    tail = f.read(_FOOTER.size + 8)
    op, length, summary_start, _, stored = _FOOTER.unpack_from(tail)
    if tail[-8:] != MAGIC or op != OP_FOOTER or length != 20 or not 8 <= (summary_start or foot) <= foot:
        return False
    if stored == 0:
        return True
    start = summary_start or foot
    f.seek(start)
    ok = crc32(f.read(foot + 25 - start)) == stored
    f.seek(0)
    return ok
