"""Damage-tolerant sequential reading of MCAP records, each with its byte offset.

The ``mcap`` library's readers either trust the summary (seeking) or raise whatever the damage happens to
trigger (stream). A recorder's file is damaged in ordinary ways — the process is killed, the disk fills,
a card flips bits — so this module walks the file record by record, checks every length against the file
size, every chunk against its CRC and every section against the file's CRCs, and stops at the first
problem with a :class:`ScanError` that says where (byte offset) and what. Records are parsed with the
``mcap`` library's own record classes.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from io import BytesIO
from typing import BinaryIO

import lz4.frame
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import EndOfFile
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    McapRecord,
    Message,
    MessageIndex,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.writer import MCAP0_MAGIC

RECORD_PREFIX_BYTES = 9  # opcode (1) + length (8)
MESSAGE_FIXED_BYTES = 22  # channel id, sequence, log time, publish time
# Footer record plus the closing magic: what a finished file ends with.
FOOTER_TAIL_BYTES = RECORD_PREFIX_BYTES + 8 + 8 + 4 + len(MCAP0_MAGIC)
# A damaged length field must not make a reader load gigabytes; real records (chunks of about 1 MiB,
# single images) are far smaller.
MAX_RECORD_BYTES = 1 << 30

_RecordReader = Callable[[ReadDataStream, int], McapRecord]
_READERS: dict[int, _RecordReader] = {
    Opcode.HEADER: lambda s, _n: Header.read(s),
    Opcode.FOOTER: lambda s, _n: Footer.read(s),
    Opcode.SCHEMA: lambda s, _n: Schema.read(s),
    Opcode.CHANNEL: lambda s, _n: Channel.read(s),
    Opcode.MESSAGE: Message.read,
    Opcode.CHUNK: lambda s, _n: Chunk.read(s),
    Opcode.MESSAGE_INDEX: lambda s, _n: MessageIndex.read(s),
    Opcode.CHUNK_INDEX: lambda s, _n: ChunkIndex.read(s),
    Opcode.ATTACHMENT: lambda s, _n: Attachment.read(s),
    Opcode.ATTACHMENT_INDEX: lambda s, _n: AttachmentIndex.read(s),
    Opcode.STATISTICS: lambda s, _n: Statistics.read(s),
    Opcode.METADATA: lambda s, _n: Metadata.read(s),
    Opcode.METADATA_INDEX: lambda s, _n: MetadataIndex.read(s),
    Opcode.SUMMARY_OFFSET: lambda s, _n: SummaryOffset.read(s),
    Opcode.DATA_END: lambda s, _n: DataEnd.read(s),
}
_CHUNK_OPCODES = frozenset({Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE})


class ScanError(Exception):
    """The first thing wrong in a file: where it is (byte offset from the start) and what it is."""

    def __init__(self, offset_bytes: int, reason: str) -> None:
        super().__init__(f"byte {offset_bytes}: {reason}")
        self.offset_bytes = offset_bytes
        self.reason = reason


@dataclass(frozen=True)
class Located:
    """A record and the byte offset at which it starts."""

    offset_bytes: int
    record: McapRecord


def _opcode_name(opcode: int) -> str:
    try:
        return Opcode(opcode).name
    except ValueError:
        return f"0x{opcode:02x}"


def parse_record(opcode: int, body: bytes, offset_bytes: int) -> McapRecord:
    """Parse one record body; anything malformed becomes a :class:`ScanError` at ``offset_bytes``."""
    reader = _READERS.get(opcode)
    if reader is None:
        # Our writer emits no custom records, so an unknown opcode here means the bytes are garbage.
        raise ScanError(offset_bytes, f"unknown record opcode 0x{opcode:02x}")
    if opcode == Opcode.MESSAGE and len(body) < MESSAGE_FIXED_BYTES:
        raise ScanError(offset_bytes, f"MESSAGE record of {len(body)} bytes is shorter than its fixed fields")
    try:
        return reader(ReadDataStream(BytesIO(body)), len(body))
    except (EndOfFile, UnicodeDecodeError, struct.error, OverflowError, MemoryError, ValueError) as exc:
        # An inner length field can be damaged too (a chunk claiming 10^19 bytes: OverflowError).
        detail = "a field runs past the record's length" if isinstance(exc, EndOfFile) else str(exc)
        raise ScanError(offset_bytes, f"malformed {_opcode_name(opcode)} record: {detail}") from None


def _read_exact(f: BinaryIO, size_bytes: int, offset_bytes: int, what: str) -> bytes:
    data = f.read(size_bytes)
    if len(data) < size_bytes:
        end = offset_bytes + len(data)
        raise ScanError(end, f"file ends at byte {end} inside {what} (truncated)")
    return data


class _Crc:
    """A running CRC-32 over bytes as they are read."""

    def __init__(self) -> None:
        self.value = 0

    def update(self, data: bytes) -> bytes:
        self.value = zlib.crc32(data, self.value)
        return data


def iter_file_records(f: BinaryIO, size_bytes: int) -> Iterator[Located]:
    """Every record of an MCAP file from its first record to its footer, checking as it goes.

    Checks: both magics, each record's length against what is left of the file, each record's fields,
    the data-section CRC at DataEnd and the summary CRC at the footer (when the writer set them).
    Raises :class:`ScanError` at the first problem, after yielding everything before it.
    """
    f.seek(0)
    crc = _Crc()
    magic = crc.update(_read_exact(f, len(MCAP0_MAGIC), 0, "the leading magic"))
    if magic != MCAP0_MAGIC:
        raise ScanError(0, f"not an MCAP file (starts with {magic!r})")
    offset = len(MCAP0_MAGIC)
    in_data_section = True
    while True:
        prefix = _read_exact(f, RECORD_PREFIX_BYTES, offset, "a record header")
        opcode, length = struct.unpack("<BQ", prefix)
        name = _opcode_name(opcode)
        if opcode == Opcode.DATA_END:
            in_data_section = False
        elif in_data_section:
            crc.update(prefix)
        remaining = size_bytes - offset - RECORD_PREFIX_BYTES
        if length > remaining:
            raise ScanError(
                offset,
                f"{name} record at byte {offset} needs {length} bytes but the file has {max(remaining, 0)} "
                "left (truncated, or a damaged length field)",
            )
        if length > MAX_RECORD_BYTES:
            raise ScanError(
                offset, f"{name} record at byte {offset} claims {length} bytes (damaged length field?)"
            )
        body = _read_exact(f, length, offset + RECORD_PREFIX_BYTES, f"a {name} record")
        if in_data_section:
            crc.update(body)
        record = parse_record(opcode, body, offset)
        if isinstance(record, DataEnd):
            _check_data_crc(record, crc.value, offset)
        if isinstance(record, Footer):
            _check_summary_crc(f, record, offset)
            _check_closing_magic(f, offset + RECORD_PREFIX_BYTES + length)
        yield Located(offset, record)
        if isinstance(record, Footer):
            return
        offset += RECORD_PREFIX_BYTES + length


def _check_data_crc(record: DataEnd, computed: int, offset_bytes: int) -> None:
    if record.data_section_crc not in (0, computed):
        raise ScanError(
            offset_bytes,
            "data section CRC mismatch: bytes before this point were altered, although every chunk's "
            "own CRC matched (the damage is in headers or indexes, not in messages)",
        )


def summary_crc(f: BinaryIO, footer: Footer, footer_offset_bytes: int) -> int:
    """CRC-32 of the summary section and the footer fields before the CRC, as the MCAP spec defines it."""
    start = footer.summary_start or footer_offset_bytes
    f.seek(start)
    covered = f.read(footer_offset_bytes + RECORD_PREFIX_BYTES + 16 - start)
    return zlib.crc32(covered)


def _check_summary_crc(f: BinaryIO, footer: Footer, offset_bytes: int) -> None:
    resume = f.tell()
    if footer.summary_start > offset_bytes:
        raise ScanError(
            offset_bytes, f"footer points to a summary at byte {footer.summary_start}, past itself"
        )
    if footer.summary_crc not in (0, summary_crc(f, footer, offset_bytes)):
        raise ScanError(
            footer.summary_start or offset_bytes,
            "summary section CRC mismatch (all messages were read; the index and statistics are damaged)",
        )
    f.seek(resume)


def _check_closing_magic(f: BinaryIO, offset_bytes: int) -> None:
    magic = _read_exact(f, len(MCAP0_MAGIC), offset_bytes, "the closing magic")
    if magic != MCAP0_MAGIC:
        raise ScanError(offset_bytes, f"bad closing magic {magic!r}")


def decompress_chunk(chunk: Chunk, offset_bytes: int) -> bytes:
    """The chunk's uncompressed records, checked against its declared size and CRC."""
    try:
        data = _decompress(chunk)
    except ScanError as exc:
        raise ScanError(offset_bytes, exc.reason) from None
    except Exception as exc:  # decoders raise assorted types for corrupt input; all mean the same here
        raise ScanError(offset_bytes, f"chunk does not decompress ({chunk.compression}): {exc}") from None
    if len(data) != chunk.uncompressed_size:
        raise ScanError(
            offset_bytes, f"chunk decompresses to {len(data)} bytes, header says {chunk.uncompressed_size}"
        )
    if chunk.uncompressed_crc != 0 and zlib.crc32(data) != chunk.uncompressed_crc:
        raise ScanError(offset_bytes, "chunk CRC mismatch (its contents were altered)")
    return data


def _decompress(chunk: Chunk) -> bytes:
    if chunk.compression == "":
        return chunk.data
    if chunk.compression == "zstd":
        # Check the frame's own size claim first, so a damaged header cannot make us allocate gigabytes.
        declared = zstandard.frame_content_size(chunk.data)
        if declared not in (-1, chunk.uncompressed_size):
            raise ScanError(0, f"zstd frame declares {declared} bytes, chunk says {chunk.uncompressed_size}")
        return zstandard.ZstdDecompressor().decompress(chunk.data, max_output_size=chunk.uncompressed_size)
    if chunk.compression == "lz4":
        return lz4.frame.decompress(chunk.data)
    raise ScanError(0, f"unsupported chunk compression {chunk.compression!r}")


def chunk_records(chunk: Chunk, offset_bytes: int) -> list[tuple[int, McapRecord]]:
    """The schema, channel and message records inside a chunk, in file order, each with its offset in
    the decompressed chunk (what the chunk's message indexes point at)."""
    data = decompress_chunk(chunk, offset_bytes)
    records: list[tuple[int, McapRecord]] = []
    inner = 0
    while inner < len(data):
        if len(data) - inner < RECORD_PREFIX_BYTES:
            raise ScanError(offset_bytes, f"chunk ends inside a record header at inner byte {inner}")
        opcode, length = struct.unpack_from("<BQ", data, inner)
        start = inner + RECORD_PREFIX_BYTES
        if start + length > len(data) or opcode not in _CHUNK_OPCODES:
            raise ScanError(offset_bytes, f"chunk holds a malformed record at inner byte {inner}")
        records.append((inner, parse_record(opcode, data[start : start + length], offset_bytes)))
        inner = start + length
    return records


def read_tail_footer(f: BinaryIO, size_bytes: int) -> tuple[Footer, int] | None:
    """The footer and its offset if the file ends like a finished MCAP file, else None."""
    if size_bytes < len(MCAP0_MAGIC) + FOOTER_TAIL_BYTES:
        return None
    offset = size_bytes - FOOTER_TAIL_BYTES
    f.seek(offset)
    tail = f.read(FOOTER_TAIL_BYTES)
    opcode, length = struct.unpack_from("<BQ", tail)
    if opcode != Opcode.FOOTER or length != 20 or tail[-len(MCAP0_MAGIC) :] != MCAP0_MAGIC:
        return None
    footer = parse_record(opcode, tail[RECORD_PREFIX_BYTES:-8], offset)
    assert isinstance(footer, Footer)
    return footer, offset


def read_summary(f: BinaryIO, size_bytes: int) -> list[McapRecord] | None:
    """The records of the summary section, if the file has one and its CRC holds; else None."""
    found = read_tail_footer(f, size_bytes)
    if found is None:
        return None
    footer, footer_offset = found
    start = footer.summary_start
    if start == 0 or start > footer_offset:
        return None
    if footer.summary_crc not in (0, summary_crc(f, footer, footer_offset)):
        return None
    f.seek(start)
    data = f.read(footer_offset - start)
    records: list[McapRecord] = []
    inner = 0
    try:
        while inner + RECORD_PREFIX_BYTES <= len(data):
            opcode, length = struct.unpack_from("<BQ", data, inner)
            body = data[inner + RECORD_PREFIX_BYTES : inner + RECORD_PREFIX_BYTES + length]
            records.append(parse_record(opcode, body, start + inner))
            inner += RECORD_PREFIX_BYTES + length
    except ScanError:
        return None
    return records if inner == len(data) else None


def earliest_log_times(f: BinaryIO, size_bytes: int) -> list[tuple[int, int]]:
    """(offset, earliest log time) of every chunk and bare message record in the data section.

    Follows record lengths and reads only each record's first bytes, so it is cheap; it stops at the
    first record that does not fit in the file. Nothing is checked: the full pass checks each record
    before using it, and a wrong time here can only make a reader hold messages longer.
    """
    starts: list[tuple[int, int]] = []
    offset = len(MCAP0_MAGIC)
    while offset + RECORD_PREFIX_BYTES <= size_bytes:
        f.seek(offset)
        head = f.read(RECORD_PREFIX_BYTES + 14)
        opcode, length = struct.unpack_from("<BQ", head)
        if opcode == Opcode.DATA_END or length > size_bytes - offset - RECORD_PREFIX_BYTES:
            break
        if opcode == Opcode.CHUNK and len(head) >= RECORD_PREFIX_BYTES + 8:
            starts.append((offset, struct.unpack_from("<Q", head, RECORD_PREFIX_BYTES)[0]))
        elif opcode == Opcode.MESSAGE and len(head) >= RECORD_PREFIX_BYTES + 14:
            starts.append((offset, struct.unpack_from("<Q", head, RECORD_PREFIX_BYTES + 6)[0]))
        offset += RECORD_PREFIX_BYTES + length
    return starts
