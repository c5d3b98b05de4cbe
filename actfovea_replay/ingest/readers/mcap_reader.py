"""MCAP files: ROS 2 (CDR), JSON and protobuf channels, decoded by ``mcap`` decoder factories.

Reading walks the records once, chunk by chunk, instead of trusting the summary, so a damaged
file still yields every readable message: a chunk that fails its CRC is skipped and its messages
are counted from the message index that follows it; a file cut short (a recorder killed mid-write)
yields everything before the cut, including the complete messages of the cut chunk.
"""

from __future__ import annotations

import dataclasses
import heapq
import io
import json
import struct
from collections.abc import Callable, Collection, Iterator
from pathlib import Path
from typing import Any

import lz4.frame
import zstandard
from mcap.decoder import DecoderFactory
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Message, MessageIndex, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk

from actfovea_replay.ingest.problems import Problem, ProblemKind
from actfovea_replay.ingest.readers.base import (
    ChannelInfo,
    Decoder,
    LogFormat,
    LogReader,
    MessageEncoding,
    RawMessage,
    UnsupportedEncoding,
)

MCAP_MAGIC = b"\x89MCAP0\r\n"
#: Largest uncompressed chunk read (1 GiB): recorders write chunks of a few MB, and a damaged
#: chunk header declaring more is refused before any buffer of that size is asked for.
MAX_CHUNK_BYTES = 1 << 30


def _check_chunk_size(chunk: Chunk) -> None:
    """Raise :class:`ValueError` for a chunk whose declared uncompressed size is implausible."""
    if not 0 <= chunk.uncompressed_size <= MAX_CHUNK_BYTES:
        msg = (
            f"chunk declares {chunk.uncompressed_size} bytes uncompressed, more than the "
            f"{MAX_CHUNK_BYTES} a chunk may hold"
        )
        raise ValueError(msg)


class JsonDecoderFactory(DecoderFactory):
    """Decodes ``json`` channels (any schema encoding) into plain dicts."""

    def decoder_for(
        self, message_encoding: str, schema: Schema | None
    ) -> Callable[[bytes], Any] | None:
        if message_encoding != "json":
            return None
        return lambda data: json.loads(bytes(data))


class _ImportOnUse(DecoderFactory):
    """A library's decoder factory, imported the first time a channel of its message encoding
    asks for a decoder: most logs are CDR only, and importing protobuf costs ~50 ms a process."""

    def __init__(self, message_encoding: str, load: Callable[[], DecoderFactory]) -> None:
        self._message_encoding = message_encoding
        self._load = load
        self._factory: DecoderFactory | None = None

    def decoder_for(
        self, message_encoding: str, schema: Schema | None
    ) -> Callable[[bytes], Any] | None:
        if message_encoding != self._message_encoding:
            return None
        if self._factory is None:
            self._factory = self._load()
        return self._factory.decoder_for(message_encoding, schema)


def _ros2_factory() -> DecoderFactory:
    from mcap_ros2.decoder import DecoderFactory as Ros2DecoderFactory

    from actfovea_replay.ingest.readers.ros2_cdr import FastRos2DecoderFactory

    # rosbags decodes the per-step types several times faster; mcap_ros2 stays the reference
    # for every other type and every message rosbags refuses (ros2_cdr's docstring).
    return FastRos2DecoderFactory(Ros2DecoderFactory())


def _protobuf_factory() -> DecoderFactory:
    from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoderFactory

    return ProtobufDecoderFactory()


def default_decoder_factories() -> list[DecoderFactory]:
    """ROS 2 CDR, protobuf and JSON, in that order; the first that accepts a channel wins."""
    return [
        _ImportOnUse("cdr", _ros2_factory),
        _ImportOnUse("protobuf", _protobuf_factory),
        JsonDecoderFactory(),
    ]


def _encoding_of(message_encoding: str) -> MessageEncoding:
    try:
        return MessageEncoding(message_encoding)
    except ValueError:
        return MessageEncoding.OTHER


def is_mcap_file(path: Path) -> bool:
    """True when ``path`` starts with the MCAP magic."""
    with path.open("rb") as stream:
        return stream.read(len(MCAP_MAGIC)) == MCAP_MAGIC


class _Scan:
    """What one pass over the records found: schemas, channels, counts and metadata."""

    def __init__(self) -> None:
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.counts: dict[int, int] = {}
        self.metadata: dict[str, dict[str, str]] = {}
        # From the summary: chunk start offsets (to resume after damage); counts are exact.
        self.chunk_offsets: list[int] = []
        self.from_summary = False


def _reason(error: BaseException) -> str:
    """A short cause for a reading error, never empty."""
    if isinstance(error, struct.error | EOFError):
        return "unexpected end of data"
    return str(error) or type(error).__name__


@dataclasses.dataclass(frozen=True, slots=True)
class _Loose:
    """A message outside any chunk (an unchunked file)."""

    message: Message


class _Walk:
    """State of one pass over the records from one offset."""

    def __init__(self) -> None:
        self.position = 0
        self.last_log_ns: int | None = None
        self.failed_chunk: Chunk | None = None
        self.lost_in_failed_chunk = 0
        self.chunk_error = ""

    def flush_failed_chunk(self, reader: LogReader) -> None:
        """Report the chunk that failed, once its message indexes have been counted."""
        chunk = self.failed_chunk
        if chunk is None:
            return
        reader.problems.append(
            Problem(
                kind=ProblemKind.CORRUPT_CHUNK,
                file=reader.display_name,
                log_ns=chunk.message_start_time,
                detail=(
                    f"corrupt chunk ({self.chunk_error}); {self.lost_in_failed_chunk} message(s) "
                    f"from log time {chunk.message_start_time} to {chunk.message_end_time} ns "
                    "skipped"
                ),
                lost_messages=self.lost_in_failed_chunk,
                lost_is_lower_bound=self.lost_in_failed_chunk == 0,
            )
        )
        self.failed_chunk, self.lost_in_failed_chunk = None, 0


class McapFileReader(LogReader):
    """One ``.mcap`` file."""

    format = LogFormat.MCAP
    has_publish_time = True

    def __init__(self, path: Path, *, display_name: str | None = None) -> None:
        super().__init__(path)
        if display_name is not None:
            self.display_name = display_name
        self._factories = default_decoder_factories()
        self._decoders: dict[str, Decoder] = {}
        self._scan = self._read_summary() or self._scan_records()
        self._by_topic = {channel.topic: channel for channel in self._scan.channels.values()}

    # -- summary -----------------------------------------------------------------------------

    def _read_summary(self) -> _Scan | None:
        """Schemas, channels and counts from the summary section, if the file has an intact one."""
        try:
            with self.path.open("rb") as stream:
                reader = make_reader(stream)
                summary = reader.get_summary()
                if summary is None or summary.statistics is None:
                    return None
                scan = _Scan()
                scan.schemas = dict(summary.schemas)
                scan.channels = dict(summary.channels)
                scan.counts = dict(summary.statistics.channel_message_counts)
                scan.chunk_offsets = sorted(i.chunk_start_offset for i in summary.chunk_indexes)
                scan.from_summary = True
                for record in reader.iter_metadata():
                    scan.metadata[record.name] = dict(record.metadata)
                return scan
        except (McapError, struct.error, EOFError, ValueError, OSError):
            return None

    def _scan_records(self) -> _Scan:
        """Fallback when the summary is missing (a truncated file): one streaming pass."""
        scan = _Scan()
        for record in self._records(scan):
            if isinstance(record, _Loose):
                record = record.message  # noqa: PLW2901
            if isinstance(record, Message):
                scan.counts[record.channel_id] = scan.counts.get(record.channel_id, 0) + 1
        # Reported again, once, when the messages are read; kept to explain an empty inventory.
        self.scan_problems = list(self.problems)
        self.problems.clear()
        return scan

    # -- LogReader ---------------------------------------------------------------------------

    def channels(self) -> dict[str, ChannelInfo]:
        result: dict[str, ChannelInfo] = {}
        for channel_id, channel in sorted(self._scan.channels.items(), key=lambda c: c[1].topic):
            schema = self._scan.schemas.get(channel.schema_id)
            result[channel.topic] = ChannelInfo(
                topic=channel.topic,
                type_name=schema.name if schema is not None else "",
                encoding=_encoding_of(channel.message_encoding),
                message_count=self._scan.counts.get(channel_id, 0),
            )
        return dict(sorted(result.items()))

    def metadata(self) -> dict[str, dict[str, str]]:
        return {name: dict(values) for name, values in self._scan.metadata.items()}

    def decoder(self, topic: str) -> Decoder:
        if topic in self._decoders:
            return self._decoders[topic]
        channel = self._by_topic[topic]
        schema = self._scan.schemas.get(channel.schema_id)
        for factory in self._factories:
            try:
                decoder = factory.decoder_for(channel.message_encoding, schema)
            except Exception as err:  # a damaged schema record: the libraries raise anything
                name = schema.name if schema else "no schema"
                reason = " ".join(str(err).split())[:200] or type(err).__name__
                msg = f"cannot parse the schema {name!r}: {reason}"
                raise UnsupportedEncoding(msg) from err
            if decoder is not None:
                self._decoders[topic] = decoder
                return decoder
        schema_text = f"{schema.encoding}:{schema.name}" if schema else "no schema"
        msg = f"no decoder for message encoding {channel.message_encoding!r} ({schema_text})"
        raise UnsupportedEncoding(msg)

    def messages(self, topics: Collection[str]) -> Iterator[RawMessage]:
        wanted = set(topics)
        heap: list[tuple[int, int, RawMessage]] = []
        order = 0
        for record in self._records(self._scan):
            if isinstance(record, Chunk):
                # Messages older than the next chunk's first message can no longer be preceded.
                while heap and heap[0][0] < record.message_start_time:
                    yield heapq.heappop(heap)[2]
                continue
            loose = isinstance(record, _Loose)
            message = record.message if isinstance(record, _Loose) else record
            channel = self._scan.channels.get(message.channel_id)
            if channel is None or channel.topic not in wanted:
                continue
            raw = RawMessage(
                topic=channel.topic,
                log_ns=message.log_time,
                publish_ns=message.publish_time,
                data=bytes(message.data),
            )
            heapq.heappush(heap, (message.log_time, order, raw))
            order += 1
            if loose:
                # Unchunked files have no chunk times to wait for: stream in file order, and only
                # an out-of-order message waits for its turn.
                while heap and heap[0][0] <= message.log_time:
                    yield heapq.heappop(heap)[2]
        while heap:
            yield heapq.heappop(heap)[2]

    # -- record walking ----------------------------------------------------------------------

    def _records(self, scan: _Scan) -> Iterator[Chunk | Message | _Loose]:
        """Yield each Chunk (as a time marker) then its messages, and every loose message.

        Schemas, channels and metadata met on the way are recorded in ``scan``. Damage becomes a
        :class:`Problem` in :attr:`problems`; reading then resumes at the next chunk the summary
        indexes, or, without a summary, salvages what precedes the damage.
        """
        first_problem = len(self.problems)
        seen: dict[int, int] = {}
        offset, skip_magic = 0, False
        while True:
            walk = _Walk()
            try:
                yield from self._walk(scan, walk, offset, skip_magic=skip_magic, seen=seen)
                break
            except (McapError, struct.error, EOFError, ValueError) as err:
                walk.flush_failed_chunk(self)
                resume = next((o for o in scan.chunk_offsets if o > walk.position), None)
                if resume is None:
                    yield from self._recover_tail(scan, walk.position, walk.last_log_ns, err)
                    break
                self.problems.append(
                    Problem(
                        kind=ProblemKind.CORRUPT_CHUNK,
                        file=self.display_name,
                        log_ns=walk.last_log_ns,
                        detail=(
                            f"unreadable records from byte {walk.position} to {resume} "
                            f"({_reason(err)}); resumed at the next indexed chunk"
                        ),
                        lost_is_lower_bound=True,
                    )
                )
                offset, skip_magic = resume, True
        if scan.from_summary:
            self._reconcile_lost(scan, seen, first_problem)

    def _walk(
        self, scan: _Scan, walk: _Walk, offset: int, *, skip_magic: bool, seen: dict[int, int]
    ) -> Iterator[Chunk | Message | _Loose]:
        with self.path.open("rb") as stream:
            stream.seek(offset)
            walk.position = offset
            records = StreamReader(stream, skip_magic=skip_magic, emit_chunks=True).records
            for record in records:
                walk.position = stream.tell()
                if walk.failed_chunk is not None and not isinstance(record, MessageIndex):
                    walk.flush_failed_chunk(self)
                if isinstance(record, Schema):
                    scan.schemas.setdefault(record.id, record)
                elif isinstance(record, Channel):
                    scan.channels.setdefault(record.id, record)
                elif isinstance(record, Metadata):
                    scan.metadata[record.name] = dict(record.metadata)
                elif isinstance(record, Message):
                    walk.last_log_ns = record.log_time
                    seen[record.channel_id] = seen.get(record.channel_id, 0) + 1
                    yield _Loose(record)
                elif isinstance(record, MessageIndex):
                    if walk.failed_chunk is not None:
                        walk.lost_in_failed_chunk += len(record.records)
                elif isinstance(record, Chunk):
                    try:
                        _check_chunk_size(record)
                        inner = breakup_chunk(record, validate_crc=True)
                    except (
                        McapError,
                        ValueError,
                        OverflowError,
                        zstandard.ZstdError,
                        RuntimeError,
                    ) as err:
                        walk.failed_chunk, walk.lost_in_failed_chunk = record, 0
                        walk.chunk_error = _reason(err)
                        continue
                    yield record
                    for message in self._chunk_messages(scan, inner):
                        walk.last_log_ns = message.log_time
                        seen[message.channel_id] = seen.get(message.channel_id, 0) + 1
                        yield message
            walk.flush_failed_chunk(self)

    def _reconcile_lost(self, scan: _Scan, seen: dict[int, int], first_problem: int) -> None:
        """With an intact summary the loss is known exactly: make the problems add up to it."""
        damage = [
            i
            for i in range(first_problem, len(self.problems))
            if self.problems[i].kind is ProblemKind.CORRUPT_CHUNK
        ]
        if not damage:
            return
        exact = sum(max(0, count - seen.get(cid, 0)) for cid, count in scan.counts.items())
        reported = sum(self.problems[i].lost_messages for i in damage)
        last = damage[-1]
        self.problems[last] = dataclasses.replace(
            self.problems[last],
            lost_messages=self.problems[last].lost_messages + max(0, exact - reported),
        )
        for i in damage:
            self.problems[i] = dataclasses.replace(self.problems[i], lost_is_lower_bound=False)

    def _chunk_messages(self, scan: _Scan, inner: list[Any]) -> Iterator[Message]:
        for item in inner:
            if isinstance(item, Schema):
                scan.schemas.setdefault(item.id, item)
            elif isinstance(item, Channel):
                scan.channels.setdefault(item.id, item)
            elif isinstance(item, Message):
                yield item

    def _recover_tail(
        self, scan: _Scan, position: int, last_log_ns: int | None, error: Exception
    ) -> Iterator[Message]:
        """The file ends inside a record: salvage the complete messages of a cut chunk."""
        size = self.path.stat().st_size
        with self.path.open("rb") as stream:
            stream.seek(position)
            tail = stream.read()
        recovered: list[Message] = []
        partial = 0
        end_time: int | None = None
        if len(tail) >= 9 and tail[0] == Opcode.CHUNK:
            recovered, partial, end_time = _salvage_chunk(tail[9:])
            yield from recovered
        lost = max(partial, 1) if recovered or partial or end_time is not None else 0
        last_time = recovered[-1].log_time if recovered else last_log_ns
        reason = _reason(error)
        detail = (
            f"file truncated at byte {size} (last complete record ends at byte {position}: "
            f"{reason}); {len(recovered)} message(s) salvaged from the cut chunk, "
            f"at least {lost} lost"
            + (f" up to log time {end_time} ns" if end_time is not None else "")
            + "; messages after the cut are unrecoverable (the index counting them is gone)"
        )
        self.problems.append(
            Problem(
                kind=ProblemKind.TRUNCATED,
                file=self.display_name,
                log_ns=last_time,
                detail=detail,
                lost_messages=lost,
                lost_is_lower_bound=True,
            )
        )
        del scan


def _salvage_chunk(body: bytes) -> tuple[list[Message], int, int | None]:
    """Complete messages in a truncated chunk record body, the count of cut ones, its end time."""
    header = struct.Struct("<QQQI")
    if len(body) < header.size + 4:
        return [], 1, None
    _, end_time, uncompressed_size, _ = header.unpack_from(body)
    offset = header.size
    (name_length,) = struct.unpack_from("<I", body, offset)
    offset += 4
    compression = body[offset : offset + name_length].decode(errors="replace")
    offset += name_length + 8  # skip the records length: it counts bytes the cut removed
    compressed = body[offset:]
    # Never more than the chunk says it holds (and never more than MAX_CHUNK_BYTES): a damaged
    # or hostile cut chunk must not decompress into gigabytes.
    limit = min(uncompressed_size, MAX_CHUNK_BYTES)
    try:
        if compression == "zstd":
            reader = zstandard.ZstdDecompressor().stream_reader(io.BytesIO(compressed))
            data = reader.read(limit)
        elif compression == "lz4":
            data = lz4.frame.LZ4FrameDecompressor().decompress(compressed, max_length=limit)
        else:
            data = compressed
    except (zstandard.ZstdError, RuntimeError, ValueError, OverflowError):
        return [], 1, end_time
    messages: list[Message] = []
    cut = 0
    stream = io.BytesIO(data[:uncompressed_size])
    view = data[:uncompressed_size]
    position = 0
    while position + 9 <= len(view):
        opcode = view[position]
        (length,) = struct.unpack_from("<Q", view, position + 1)
        start = position + 9
        if start + length > len(view):
            cut += int(opcode == Opcode.MESSAGE)
            break
        if opcode == Opcode.MESSAGE:
            channel_id, sequence, log_time, publish_time = struct.unpack_from("<HIQQ", view, start)
            payload = view[start + 22 : start + length]
            messages.append(
                Message(
                    channel_id=channel_id,
                    sequence=sequence,
                    log_time=log_time,
                    publish_time=publish_time,
                    data=bytes(payload),
                )
            )
        position = start + length
    del stream
    if position < len(view) and cut == 0:
        cut = 1
    return messages, cut, end_time


def open_mcap(path: Path) -> LogReader:
    """Reader factory for ``.mcap`` files."""
    return McapFileReader(path)
