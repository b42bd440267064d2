"""One MCAP file with JSON channels, and a reader that also takes a file cut short.

The file is written unchunked: every message goes to the file object at once, and ``flush``
hands it to the operating system, so a crash loses only what came after the last flush.
(The mcap writer closes a chunk only when it is full; unchunked, a reader without the index
reads the file front to back, which Foxglove does for unindexed files.)
"""

from __future__ import annotations

import contextlib
import io
import json
import logging
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Message, Schema
from mcap.writer import MCAP0_MAGIC as MAGIC
from mcap.writer import CompressionType, Writer

from server.recording.channels import ChannelSpec
from server.recording.messages import encode

log = logging.getLogger("graspd.recording")


class McapFile:
    """Written from one thread at a time; after the first error every call does nothing."""

    def __init__(self, path: Path, channels: list[ChannelSpec]) -> None:
        self.path = path
        self._specs = channels
        self._file: IO[bytes] | None = None
        self._writer: Writer | None = None
        self._ids: dict[str, int] = {}
        self._seq: dict[str, int] = {}
        self.counts: dict[str, int] = {}
        """Messages written, by topic."""
        self.error: str | None = None

    def open(self) -> None:
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = open(self.path, "xb")  # noqa: SIM115 -- closed in close()
            writer = Writer(self._file, compression=CompressionType.NONE, use_chunking=False)
            writer.start(profile="", library="graspd")
            schemas: dict[str, int] = {}
            for spec in self._specs:
                if spec.schema_name not in schemas:
                    schemas[spec.schema_name] = writer.register_schema(
                        spec.schema_name, "jsonschema", spec.schema_data()
                    )
                self._ids[spec.topic] = writer.register_channel(
                    spec.topic, "json", schemas[spec.schema_name]
                )
            self._writer = writer
            self._file.flush()
        except Exception as e:
            self._fail("open", e)

    def write(self, topic: str, log_time_ns: int, message: Any) -> None:
        if self._writer is None or self.error is not None:
            return
        try:
            seq = self._seq.get(topic, 0) + 1
            self._writer.add_message(
                self._ids[topic], log_time_ns, encode(message), log_time_ns, sequence=seq
            )
            self._seq[topic] = seq
            self.counts[topic] = self.counts.get(topic, 0) + 1
        except Exception as e:
            self._fail("write", e)

    def flush(self) -> None:
        if self._file is not None and self.error is None:
            try:
                self._file.flush()
            except Exception as e:
                self._fail("flush", e)

    def close(self) -> None:
        """Write the summary (the index of schemas, channels, counts) and close the file."""
        try:
            if self._writer is not None and self.error is None:
                self._writer.finish()
        except Exception as e:
            self._fail("finish", e)
        finally:
            if self._file is not None:
                with contextlib.suppress(OSError):
                    self._file.close()
            self._file = self._writer = None

    def _fail(self, what: str, e: Exception) -> None:
        self.error = f"{what}: {type(e).__name__}: {e}"
        log.error("event=recording_failed file=%s error=%s", self.path, self.error)


@dataclass(frozen=True)
class ReadMessage:
    topic: str
    """The channel's topic."""
    schema_name: str | None
    """Its schema's name."""
    log_time_ns: int
    """When the message was logged."""
    data: bytes
    """The message as written (JSON)."""

    def json(self) -> Any:
        return json.loads(self.data)


def read_messages(path: Path | str) -> Iterator[ReadMessage]:
    """Every message in file order, up to where the file ends, closed or not.

    A file cut short by a crash has no summary and may end inside a record: reading stops
    before the first record that does not fit in the file (the mcap stream reader would hand
    back such a record's bytes truncated).
    """
    data = Path(path).read_bytes()
    if not data.startswith(MAGIC):
        raise McapError(f"{path}: not an MCAP file")
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    pos = len(MAGIC)
    while pos + 9 <= len(data):
        opcode, length = struct.unpack_from("<BQ", data, pos)
        start, end = pos + 9, pos + 9 + length
        if end > len(data):
            return
        body = ReadDataStream(io.BytesIO(data[start:end]))
        if opcode == Opcode.SCHEMA:
            schema = Schema.read(body)
            schemas[schema.id] = schema
        elif opcode == Opcode.CHANNEL:
            channel = Channel.read(body)
            channels[channel.id] = channel
        elif opcode == Opcode.MESSAGE:
            msg = Message.read(body, length)
            ch = channels.get(msg.channel_id)
            if ch is not None:
                sch = schemas.get(ch.schema_id)
                yield ReadMessage(ch.topic, sch.name if sch else None, msg.log_time, msg.data)
        elif opcode in (Opcode.DATA_END, Opcode.FOOTER):
            return  # the summary repeats what the data section held
        pos = end
