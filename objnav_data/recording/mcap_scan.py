"""A fast, read-only scan of the messages of an MCAP file, for the replay hot path.

It follows the MCAP spec's record layout (opcode, u64 length, fields) over the memory-mapped
file and yields message payloads as zero-copy memoryviews, chunk by chunk. A torn tail (a file
cut by a crash) ends the scan at the last whole record. Everything else about MCAP (indexes,
summaries, writing, validation) is left to the `mcap` library; this exists because its
pure-Python record parsing costs about 20 microseconds a message, which caps replay reads.
"""

from __future__ import annotations

import mmap
import struct
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

MAGIC = b"\x89MCAP0\r\n"
OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK, OP_DATA_END = 0x03, 0x04, 0x05, 0x06, 0x0F
_U16, _U32, _U64 = struct.Struct("<H"), struct.Struct("<I"), struct.Struct("<Q")
_MSG_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time


def _raw_image_numbers() -> tuple[int, int, int, int]:
    from foxglove_schemas_protobuf.RawImage_pb2 import RawImage

    f = RawImage.DESCRIPTOR.fields_by_name
    return f["width"].number, f["height"].number, f["encoding"].number, f["data"].number


RAW_WIDTH, RAW_HEIGHT, RAW_ENCODING, RAW_DATA = _raw_image_numbers()


class NotMcap(ValueError):
    pass


def _string(buf, pos: int) -> tuple[str, int]:
    n = _U32.unpack_from(buf, pos)[0]
    return bytes(buf[pos + 4:pos + 4 + n]).decode(), pos + 4 + n


def _records(buf, pos: int, end: int) -> Iterator[tuple[int, int, int]]:
    """(opcode, content start, content end) of whole records in buf[pos:end]."""
    while pos + 9 <= end:
        op = buf[pos]
        length = _U64.unpack_from(buf, pos + 1)[0]
        start = pos + 9
        stop = start + length
        if stop > end:
            return  # torn record
        yield op, start, stop
        pos = stop


def _decompress(compression: str, data) -> bytes | memoryview:
    if compression == "":
        return data
    if compression == "zstd":
        import zstandard

        return zstandard.ZstdDecompressor().decompress(bytes(data))
    if compression == "lz4":
        import lz4.frame

        return lz4.frame.decompress(bytes(data))
    raise NotMcap(f"unsupported chunk compression {compression!r}")


@contextmanager
def scan(path: str | Path) -> Iterator[Iterator[tuple[str, str, memoryview, int]]]:
    """`with scan(path) as messages:` (topic, schema name, payload, log time ns) of every readable message.

    The file is memory-mapped; payloads are zero-copy views, valid only inside the block (copy
    what you keep, and drop the views before leaving it).
    """
    with open(path, "rb") as f:
        if f.seek(0, 2) < len(MAGIC):
            raise NotMcap("file too short for MCAP")
        mm = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
    buf = memoryview(mm)
    try:
        if bytes(buf[:8]) != MAGIC:
            raise NotMcap("no MCAP magic")
        yield _scan(buf, 8, len(buf), {}, {})
    finally:
        try:
            buf.release()
            mm.close()
        except BufferError:  # a view escaped (an error mid-scan): the mapping closes when it is collected
            pass


def _scan(buf, pos, end, schemas, channels) -> Iterator[tuple[str, str, memoryview, int]]:
    for op, a, b in _records(buf, pos, end):
        if op == OP_MESSAGE:
            cid = _U16.unpack_from(buf, a)[0]
            topic, schema = channels.get(cid, ("", ""))
            yield topic, schema, buf[a + _MSG_HEAD.size:b], _U64.unpack_from(buf, a + 6)[0]
        elif op == OP_CHUNK:
            p = a + 8 + 8 + 8 + 4
            compression, p = _string(buf, p)
            n = _U64.unpack_from(buf, p)[0]
            data = _decompress(compression, buf[p + 8:p + 8 + n])
            inner = memoryview(data) if not isinstance(data, memoryview) else data
            yield from _scan(inner, 0, len(inner), schemas, channels)
        elif op == OP_SCHEMA:
            sid = _U16.unpack_from(buf, a)[0]
            schemas[sid] = _string(buf, a + 2)[0]
        elif op == OP_CHANNEL:
            cid, sid = _U16.unpack_from(buf, a)[0], _U16.unpack_from(buf, a + 2)[0]
            channels[cid] = (_string(buf, a + 4)[0], schemas.get(sid, ""))
        elif op == OP_DATA_END:
            return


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
