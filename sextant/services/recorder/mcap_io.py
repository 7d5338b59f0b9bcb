"""Sextant recordings: MCAP files of raw protobuf messages with their schemas embedded.

- :class:`RecordingWriter` stores each payload byte for byte on one channel per (topic, type), with the
  type's FileDescriptorSet as the channel's schema, so ``mcap`` tools, Foxglove and
  ``mcap_protobuf.decoder.DecoderFactory`` can decode it. Chunks are zstd (or lz4) compressed, cut by
  size or by log-time span, and pushed to disk as they are cut, so a crash leaves a readable prefix.
  Viewable types also get a Foxglove companion channel (see :mod:`.foxglove`).
- :func:`read_recording` yields the messages in log-time order. It reads the file front to back and
  needs no summary; on damage it yields everything before it and then raises :class:`RecordingDamaged`,
  so a replayer plays what is readable and then reports.
- :func:`recording_info` summarises a file (channels, counts, time span) and says whether and where it
  is damaged.
"""

from __future__ import annotations

import heapq
import logging
import os
from bisect import bisect_right
from collections import Counter
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from importlib.metadata import PackageNotFoundError, version
from itertools import count
from typing import BinaryIO, Literal, Self

from google.protobuf import descriptor_pool
from google.protobuf.descriptor import Descriptor, FileDescriptor
from google.protobuf.descriptor_pb2 import FileDescriptorSet
from google.protobuf.message import DecodeError
from google.protobuf.message import Message as ProtoMessage
from mcap.records import Channel, Chunk, Footer, Header, McapRecord, Message, MessageIndex, Schema, Statistics
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType
from mcap.writer import Writer as McapWriter

from sextant.schemas import LaserScan, PoseEstimate, UnknownMessageType, message_type
from sextant.services.recorder.foxglove import (
    COMPANION_METADATA_KEY,
    CONVERTERS,
    DEFAULT_LASER_MOUNT,
    companion_topic,
    mount_transform,
    pose_transform,
    transform_topic,
)
from sextant.services.recorder.scan import (
    MESSAGE_FIXED_BYTES,
    RECORD_PREFIX_BYTES,
    ScanError,
    chunk_records,
    earliest_log_times,
    iter_file_records,
    read_summary,
)

log = logging.getLogger(__name__)

Compression = Literal["zstd", "lz4", "none"]
_MCAP_COMPRESSION: dict[str, CompressionType] = {
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
    "none": CompressionType.NONE,
}
DEFAULT_CHUNK_SIZE_BYTES = 1 << 20
DEFAULT_CHUNK_SPAN_NS = 1_000_000_000  # a crash loses at most about this much recorded time
_MESSAGE_RECORD_OVERHEAD_BYTES = RECORD_PREFIX_BYTES + MESSAGE_FIXED_BYTES
# The mcap writer must never cut a chunk on its own: chunks are cut (and flushed) by RecordingWriter.
_MCAP_NEVER_CUTS_BYTES = 1 << 62
_UINT64_LIMIT = 1 << 64
_END_OF_TIME_NS = _UINT64_LIMIT


def _library() -> str:
    try:
        sextant_version = version("sextant")
    except PackageNotFoundError:
        sextant_version = "0"
    return f"sextant/{sextant_version} {LIBRARY_IDENTIFIER}"


@dataclass(frozen=True, slots=True)
class RecordedMessage:
    topic: str
    type_name: str  # full protobuf name of the channel's schema, e.g. "sextant.v1.LaserScan"
    payload: bytes
    log_time_ns: int
    publish_time_ns: int


class RecordingDamaged(Exception):
    """A recording is damaged (truncated, overwritten, not MCAP).

    ``offset_bytes`` is where the first problem is, ``reason`` what it is, and ``messages_readable`` how
    many messages (on all channels, Foxglove companions included) come before it and were read.
    """

    def __init__(self, path: str, offset_bytes: int, reason: str, messages_readable: int) -> None:
        self.path = path
        self.offset_bytes = offset_bytes
        self.reason = reason
        self.messages_readable = messages_readable
        super().__init__(path, offset_bytes, reason, messages_readable)

    def __str__(self) -> str:
        return (
            f"{self.path}: damaged at byte {self.offset_bytes}: {self.reason}; "
            f"{self.messages_readable} messages before it are readable"
        )


@dataclass(frozen=True)
class ChannelInfo:
    channel_id: int
    topic: str
    type_name: str
    schema_encoding: str
    message_encoding: str
    message_count: int
    companion_of: str | None  # the topic a Foxglove companion channel was converted from


@dataclass(frozen=True)
class RecordingInfo:
    path: str
    size_bytes: int
    library: str
    channels: tuple[ChannelInfo, ...]
    message_count: int  # messages readable
    chunk_count: int
    compression: tuple[str, ...]
    start_time_ns: int | None  # log time of the first readable message
    end_time_ns: int | None
    has_summary: bool  # the file was closed properly (summary and index present and intact)
    indexed_message_count: int | None  # what the summary says the file holds, when it has an intact one
    damage: RecordingDamaged | None

    @property
    def duration_ns(self) -> int:
        if self.start_time_ns is None or self.end_time_ns is None:
            return 0
        return self.end_time_ns - self.start_time_ns


# --- writing ---------------------------------------------------------------------------------------


def message_descriptor(type_name: str) -> Descriptor:
    """The descriptor of a Sextant type ("sextant.v1.X" or "X") or any type in the default protobuf pool
    (e.g. "foxglove.LaserScan")."""
    try:
        return message_type(type_name).DESCRIPTOR
    except UnknownMessageType as unknown:
        error = unknown
    try:
        return descriptor_pool.Default().FindMessageTypeByName(type_name)
    except KeyError:
        raise error from None


def file_descriptor_set(descriptor: Descriptor) -> FileDescriptorSet:
    """The .proto file defining ``descriptor`` and every file it imports, dependencies first."""
    fds = FileDescriptorSet()
    seen: set[str] = set()

    def add(file: FileDescriptor) -> None:
        if file.name in seen:
            return
        seen.add(file.name)
        for dependency in file.dependencies:
            add(dependency)
        file.CopyToProto(fds.file.add())

    add(descriptor.file)
    return fds


def _check_time_ns(name: str, value: int) -> None:
    if not isinstance(value, int) or not 0 <= value < _UINT64_LIMIT:
        raise ValueError(f"{name} must be an integer number of nanoseconds in [0, 2**64), got {value!r}")


class RecordingWriter:
    """Writes a Sextant recording; use as a context manager (closing writes the summary and index).

    Not thread-safe: call it from one thread (a recorder hands samples over from Zenoh's threads).

    ``chunk_size_bytes`` and ``chunk_span_ns`` (of log time) bound a chunk; each chunk is flushed (and
    fsynced if ``fsync``) when cut, and :meth:`flush` cuts one on demand (a recorder calls it on a timer
    when traffic is slow). ``foxglove_companions`` adds the Foxglove channels of :mod:`.foxglove`, with
    the transforms of each robot's poses and of its laser's ``laser_mount`` (x_m, y_m, yaw_rad on the robot).
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        compression: Compression = "zstd",
        chunk_size_bytes: int = DEFAULT_CHUNK_SIZE_BYTES,
        chunk_span_ns: int = DEFAULT_CHUNK_SPAN_NS,
        foxglove_companions: bool = True,
        laser_mount: tuple[float, float, float] = DEFAULT_LASER_MOUNT,
        fsync: bool = True,
    ) -> None:
        if compression not in _MCAP_COMPRESSION:
            raise ValueError(
                f"compression must be one of {', '.join(_MCAP_COMPRESSION)}, got {compression!r}"
            )
        if chunk_size_bytes <= 0 or chunk_span_ns <= 0:
            raise ValueError("chunk_size_bytes and chunk_span_ns must be positive")
        self.path = os.fspath(path)
        self._chunk_size_bytes = chunk_size_bytes
        self._chunk_span_ns = chunk_span_ns
        self._foxglove_companions = foxglove_companions
        self._laser_mount = laser_mount
        self._mounts_written: set[tuple[str, str]] = set()  # (scan topic, frame) whose mount is written
        self._fsync = fsync
        self._file: BinaryIO = open(self.path, "wb")  # noqa: SIM115 - closed by close()
        try:
            self._mcap = McapWriter(
                self._file,
                chunk_size=_MCAP_NEVER_CUTS_BYTES,
                compression=_MCAP_COMPRESSION[compression],
                enable_data_crcs=True,
            )
            self._mcap.start(profile="", library=_library())
        except BaseException:
            self._file.close()
            raise
        self._schema_ids: dict[str, int] = {}
        self._channel_ids: dict[tuple[str, str], int] = {}
        self._sequences: Counter[int] = Counter()
        self._undecodable_topics: set[str] = set()
        self._chunk_bytes = 0
        self._chunk_first_log_ns: int | None = None
        self._closed = False

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    def write(
        self,
        topic: str,
        type_name: str,
        payload: bytes,
        log_time_ns: int,
        publish_time_ns: int | None = None,
    ) -> None:
        """Record one serialized message of ``type_name`` on ``topic``, unchanged.

        Raises UnknownMessageType for a type without a known schema, ValueError for bad times.
        """
        if self._closed:
            raise ValueError(f"{self.path}: write after close")
        publish_ns = log_time_ns if publish_time_ns is None else publish_time_ns
        _check_time_ns("log_time_ns", log_time_ns)
        _check_time_ns("publish_time_ns", publish_ns)
        descriptor = message_descriptor(type_name)
        data = bytes(payload)
        self._add(topic, descriptor, data, log_time_ns, publish_ns, {})
        if self._foxglove_companions:
            self._add_companion(topic, descriptor, data, log_time_ns, publish_ns)
        self._maybe_cut_chunk(log_time_ns)

    def write_view(self, topic: str, message: ProtoMessage, log_time_ns: int, source: str) -> None:
        """Record a message already in a Foxglove schema, drawn from ``source`` (e.g. the map file).

        It is a companion channel: replay leaves it out, ``sextant info`` names its source.
        """
        if self._closed:
            raise ValueError(f"{self.path}: write after close")
        _check_time_ns("log_time_ns", log_time_ns)
        self._add_message(topic, message, log_time_ns, log_time_ns, {COMPANION_METADATA_KEY: source})
        self._maybe_cut_chunk(log_time_ns)

    def flush(self) -> None:
        """Cut the chunk in progress and push it to disk: everything written so far survives a crash."""
        if self._closed:
            return
        self._mcap.flush()
        if self._fsync:
            os.fsync(self._file.fileno())
        self._chunk_bytes = 0
        self._chunk_first_log_ns = None

    def close(self) -> None:
        """Write the last chunk, the summary and the index; idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            self._mcap.finish()
            self._file.flush()
            if self._fsync:
                os.fsync(self._file.fileno())
        finally:
            self._file.close()

    def _add(
        self,
        topic: str,
        descriptor: Descriptor,
        payload: bytes,
        log_time_ns: int,
        publish_time_ns: int,
        metadata: dict[str, str],
    ) -> None:
        channel_id = self._channel_id(topic, descriptor, metadata)
        sequence = self._sequences[channel_id]
        self._sequences[channel_id] = (sequence + 1) % (1 << 32)
        self._mcap.add_message(
            channel_id=channel_id,
            log_time=log_time_ns,
            data=payload,
            publish_time=publish_time_ns,
            sequence=sequence,
        )
        self._chunk_bytes += len(payload) + _MESSAGE_RECORD_OVERHEAD_BYTES
        if self._chunk_first_log_ns is None:
            self._chunk_first_log_ns = log_time_ns

    def _channel_id(self, topic: str, descriptor: Descriptor, metadata: dict[str, str]) -> int:
        key = (topic, descriptor.full_name)
        if key not in self._channel_ids:
            self._channel_ids[key] = self._mcap.register_channel(
                topic=topic,
                message_encoding=MessageEncoding.Protobuf,
                schema_id=self._schema_id(descriptor),
                metadata=metadata,
            )
        return self._channel_ids[key]

    def _schema_id(self, descriptor: Descriptor) -> int:
        if descriptor.full_name not in self._schema_ids:
            data = file_descriptor_set(descriptor).SerializeToString()
            self._schema_ids[descriptor.full_name] = self._mcap.register_schema(
                name=descriptor.full_name, encoding=SchemaEncoding.Protobuf, data=data
            )
            self._chunk_bytes += len(data)
        return self._schema_ids[descriptor.full_name]

    def _add_companion(
        self, topic: str, descriptor: Descriptor, payload: bytes, log_time_ns: int, publish_time_ns: int
    ) -> None:
        convert = CONVERTERS.get(descriptor.full_name)
        if convert is None:
            return
        try:
            message = message_type(descriptor.full_name).FromString(payload)
        except DecodeError:
            if topic not in self._undecodable_topics:  # the raw payload is kept; say so once per topic
                self._undecodable_topics.add(topic)
                name = descriptor.full_name
                log.warning(
                    "%s: payload on %s is not a valid %s; no Foxglove companion", self.path, topic, name
                )
            return
        metadata = {COMPANION_METADATA_KEY: topic}
        companion = convert(message)
        if companion is not None:
            self._add_message(companion_topic(topic), companion, log_time_ns, publish_time_ns, metadata)
        transform = None
        if isinstance(message, PoseEstimate):
            transform = pose_transform(message)
        elif isinstance(message, LaserScan) and (topic, message.header.frame_id) not in self._mounts_written:
            self._mounts_written.add((topic, message.header.frame_id))
            transform = mount_transform(message, self._laser_mount)
        if transform is not None:
            self._add_message(transform_topic(topic), transform, log_time_ns, publish_time_ns, metadata)

    def _add_message(
        self, topic: str, message: ProtoMessage, log_ns: int, publish_ns: int, metadata: dict[str, str]
    ) -> None:
        self._add(topic, message.DESCRIPTOR, message.SerializeToString(), log_ns, publish_ns, metadata)

    def _maybe_cut_chunk(self, log_time_ns: int) -> None:
        first_ns = self._chunk_first_log_ns
        span_reached = first_ns is not None and log_time_ns - first_ns >= self._chunk_span_ns
        if self._chunk_bytes >= self._chunk_size_bytes or span_reached:
            self.flush()


# --- reading ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Batch:
    """The messages of one chunk (or one bare message record), in file order."""

    offset_bytes: int
    messages: list[Message]


@dataclass
class _Scan:
    """What a front-to-back pass has learned so far; filled in as the pass proceeds."""

    path: str
    size_bytes: int
    header: Header | None = None
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    chunk_count: int = 0
    compressions: set[str] = field(default_factory=set)
    messages_read: int = 0
    footer: Footer | None = None
    damage: RecordingDamaged | None = None
    chunk_index: dict[int, set[tuple[int, int]]] = field(default_factory=dict)
    """The last chunk's messages per channel as (log time, offset in the chunk): what its message
    index records must list."""


@dataclass(frozen=True)
class _Horizon:
    """For each chunk (or bare message) in file order, the earliest log time in it or anywhere after it:
    what lets a front-to-back reader release messages in log-time order without reading ahead."""

    offsets_bytes: list[int]
    earliest_from_ns: list[int]


def _horizon(f: BinaryIO, size_bytes: int) -> _Horizon:
    starts = earliest_log_times(f, size_bytes)
    earliest: list[int] = []
    running_ns = _END_OF_TIME_NS
    for _offset, start_ns in reversed(starts):
        running_ns = min(running_ns, start_ns)
        earliest.append(running_ns)
    return _Horizon([offset for offset, _ in starts], earliest[::-1])


def _release_before_ns(batch: _Batch, horizon: _Horizon) -> int:
    """Messages earlier than this can be yielded once ``batch`` is read: nothing later in the file is."""
    later = bisect_right(horizon.offsets_bytes, batch.offset_bytes)
    return horizon.earliest_from_ns[later] if later < len(horizon.offsets_bytes) else _END_OF_TIME_NS


def _in_log_time_order(
    batches: Iterable[_Batch], release_before_ns: Callable[[_Batch], int]
) -> Iterator[Message]:
    """Merge batches into log-time order (ties in file order), holding only what may still be overtaken."""
    pending: list[tuple[int, int, Message]] = []
    file_order = count()
    for batch in batches:
        for message in batch.messages:
            heapq.heappush(pending, (message.log_time, next(file_order), message))
        bound_ns = release_before_ns(batch)
        while pending and pending[0][0] < bound_ns:
            yield heapq.heappop(pending)[2]
    while pending:
        yield heapq.heappop(pending)[2]


def _indexed_message_count(f: BinaryIO, size_bytes: int) -> int | None:
    """The message count in the file's statistics, if it has an intact summary."""
    records = read_summary(f, size_bytes) or []
    stats = next((r for r in records if isinstance(r, Statistics)), None)
    return None if stats is None else stats.message_count


def _define(record: McapRecord, offset_bytes: int, scan: _Scan) -> None:
    """Register a schema or channel (summaries repeat them; a repeat must agree)."""
    if isinstance(record, Schema):
        known: dict[int, Schema] | dict[int, Channel] = scan.schemas
    elif isinstance(record, Channel):
        known = scan.channels
        if record.schema_id != 0 and record.schema_id not in scan.schemas:
            raise ScanError(
                offset_bytes, f"channel {record.id} refers to undefined schema {record.schema_id}"
            )
    else:
        return
    if record.id in known and known[record.id] != record:
        raise ScanError(
            offset_bytes, f"conflicting definitions of {type(record).__name__.lower()} {record.id}"
        )
    known[record.id] = record  # type: ignore[assignment]


def _check_message(message: Message, offset_bytes: int, scan: _Scan) -> None:
    if message.channel_id not in scan.channels:
        raise ScanError(offset_bytes, f"message on channel {message.channel_id}, which is never defined")


def _take_chunk(chunk: Chunk, offset_bytes: int, scan: _Scan) -> _Batch:
    messages: list[Message] = []
    scan.chunk_index = {}
    for inner_bytes, record in chunk_records(chunk, offset_bytes):
        if isinstance(record, Message):
            _check_message(record, offset_bytes, scan)
            messages.append(record)
            scan.chunk_index.setdefault(record.channel_id, set()).add((record.log_time, inner_bytes))
        else:
            _define(record, offset_bytes, scan)
    if messages:
        times_ns = [m.log_time for m in messages]
        if (min(times_ns), max(times_ns)) != (chunk.message_start_time, chunk.message_end_time):
            raise ScanError(offset_bytes, "chunk header's time range disagrees with its messages")
    scan.chunk_count += 1
    scan.compressions.add(chunk.compression or "none")
    return _Batch(offset_bytes, messages)


def _take(offset_bytes: int, record: McapRecord, scan: _Scan) -> _Batch | None:
    if scan.header is None:
        if not isinstance(record, Header):
            raise ScanError(offset_bytes, f"first record is {type(record).__name__}, not a Header")
        scan.header = record
    elif isinstance(record, Chunk):
        return _take_chunk(record, offset_bytes, scan)
    elif isinstance(record, Message):
        _check_message(record, offset_bytes, scan)
        return _Batch(offset_bytes, [record])
    elif isinstance(record, Footer):
        scan.footer = record
    elif isinstance(record, MessageIndex):
        if set(record.records) != scan.chunk_index.get(record.channel_id, set()):
            why = f"message index of channel {record.channel_id} disagrees with the chunk before it"
            raise ScanError(offset_bytes, why)
    else:
        _define(record, offset_bytes, scan)
    return None


def _batches(f: BinaryIO, scan: _Scan) -> Iterator[_Batch]:
    """The file's message batches front to back; on damage, stop and record it in ``scan.damage``."""
    try:
        for located in iter_file_records(f, scan.size_bytes):
            batch = _take(located.offset_bytes, located.record, scan)
            if batch is not None and batch.messages:
                scan.messages_read += len(batch.messages)
                yield batch
    except ScanError as exc:
        scan.damage = RecordingDamaged(scan.path, exc.offset_bytes, exc.reason, scan.messages_read)


def _recorded(message: Message, scan: _Scan) -> RecordedMessage:
    channel = scan.channels[message.channel_id]
    schema = scan.schemas.get(channel.schema_id)
    return RecordedMessage(
        topic=channel.topic,
        type_name=schema.name if schema is not None else "",
        payload=message.data,
        log_time_ns=message.log_time,
        publish_time_ns=message.publish_time,
    )


def read_recording(path: str | os.PathLike[str], *, companions: bool = False) -> Iterator[RecordedMessage]:
    """Every readable message of a recording, in log-time order (ties in the order written).

    Foxglove companion channels are skipped unless ``companions``. If the file is damaged, everything
    before the damage is yielded and then :class:`RecordingDamaged` is raised; OSError if it cannot be
    opened.
    """
    name = os.fspath(path)
    with open(name, "rb") as f:
        scan = _Scan(name, os.fstat(f.fileno()).st_size)
        horizon = _horizon(f, scan.size_bytes)
        for message in _in_log_time_order(_batches(f, scan), lambda b: _release_before_ns(b, horizon)):
            if companions or COMPANION_METADATA_KEY not in scan.channels[message.channel_id].metadata:
                yield _recorded(message, scan)
    if scan.damage is not None:
        raise scan.damage


def _channel_info(channel: Channel, scan: _Scan, message_count: int) -> ChannelInfo:
    schema = scan.schemas.get(channel.schema_id)
    return ChannelInfo(
        channel_id=channel.id,
        topic=channel.topic,
        type_name=schema.name if schema is not None else "",
        schema_encoding=schema.encoding if schema is not None else "",
        message_encoding=channel.message_encoding,
        message_count=message_count,
        companion_of=channel.metadata.get(COMPANION_METADATA_KEY),
    )


def recording_info(path: str | os.PathLike[str]) -> RecordingInfo:
    """Channels, counts and time span of everything readable, and the damage if any (never raises
    RecordingDamaged; OSError if the file cannot be opened). Reads and checks the whole file."""
    name = os.fspath(path)
    counts: Counter[int] = Counter()
    start_ns: int | None = None
    end_ns: int | None = None
    with open(name, "rb") as f:
        scan = _Scan(name, os.fstat(f.fileno()).st_size)
        indexed_count = _indexed_message_count(f, scan.size_bytes)
        for batch in _batches(f, scan):
            times_ns = [m.log_time for m in batch.messages]
            counts.update(m.channel_id for m in batch.messages)
            start_ns = min(times_ns) if start_ns is None else min(start_ns, *times_ns)
            end_ns = max(times_ns) if end_ns is None else max(end_ns, *times_ns)
    return RecordingInfo(
        path=name,
        size_bytes=scan.size_bytes,
        library=scan.header.library if scan.header is not None else "",
        channels=tuple(_channel_info(c, scan, counts[c.id]) for c in sorted(scan.channels.values(), key=_id)),
        message_count=scan.messages_read,
        chunk_count=scan.chunk_count,
        compression=tuple(sorted(scan.compressions)),
        start_time_ns=start_ns,
        end_time_ns=end_ns,
        has_summary=scan.damage is None and scan.footer is not None and scan.footer.summary_start != 0,
        indexed_message_count=indexed_count,
        damage=scan.damage,
    )


def _id(channel: Channel) -> int:
    return channel.id
