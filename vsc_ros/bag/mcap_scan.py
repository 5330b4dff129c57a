"""The bytes of one MCAP file, read without trusting them: its summary (finished files: footer, magic, summary
CRC, every chunk's CRC) or a linear scan that stops cleanly at the last complete record (a file cut short by a
crash). :mod:`vsc_ros.bag.reader` reads bags through it, :mod:`vsc_ros.bag.recover` rewrites unfinished files from
its scan.
"""
from __future__ import annotations

import io
import os
import struct
import zlib
from pathlib import Path
from typing import Any

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, DataEnd, Footer, Message, Schema
from mcap.stream_reader import StreamReader, breakup_chunk

MCAP_MAGIC = b"\x89MCAP0\r\n"
_FOOTER_RECORD_SIZE = 1 + 8 + 8 + 8 + 4  # opcode, length, summary_start, summary_offset_start, crc


class BagError(ValueError):
    """A bag cannot be opened or read. The message is one line naming the path and the cause."""


def one_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0]}" if text else type(exc).__name__


def read_summary(path: Path, size: int):
    """The summary of a finished MCAP (valid footer, trailing magic, statistics), else ``None``."""
    if size < 8 + _FOOTER_RECORD_SIZE + 8:
        return None
    try:
        with open(path, "rb") as fh:
            fh.seek(-8, io.SEEK_END)
            if fh.read(8) != MCAP_MAGIC:
                return None
            fh.seek(-(8 + _FOOTER_RECORD_SIZE), io.SEEK_END)
            rec = fh.read(_FOOTER_RECORD_SIZE)
            if rec[0] != Opcode.FOOTER or struct.unpack_from("<Q", rec, 1)[0] != 20:
                return None
            summary_crc_ok = _summary_crc_ok(fh, rec, size)
            fh.seek(0)
            summary = make_reader(fh).get_summary()
    except Exception:  # noqa: BLE001 - anything wrong with the tail means "not finished"
        return None
    if not summary_crc_ok:
        raise BagError(f"{path}: its summary section fails its CRC check: the file is corrupt")
    if summary is None or summary.statistics is None:
        return None
    return summary


def _summary_crc_ok(fh, footer: bytes, size: int) -> bool:
    """The footer's summary CRC (over summary start .. the footer's summary_offset_start) holds, or is 0 (none)."""
    summary_start = struct.unpack_from("<Q", footer, 9)[0]
    summary_crc = struct.unpack_from("<I", footer, 25)[0]
    if summary_start == 0 or summary_crc == 0:
        return True
    end = size - 8 - 4
    if not 8 <= summary_start <= end:
        return False
    fh.seek(summary_start)
    return zlib.crc32(fh.read(end - summary_start)) == summary_crc


def failed_chunks(path: Path, summary) -> list[str]:
    """Each chunk of a finished file read whole and its CRC checked: a description of each that fails."""
    failed = []
    with open(path, "rb") as fh:
        for index in summary.chunk_indexes:
            try:
                fh.seek(index.chunk_start_offset)
                opcode, _length = struct.unpack("<BQ", fh.read(9))
                if opcode != Opcode.CHUNK:
                    raise ValueError(f"opcode {opcode:#x} where the index has a chunk")
                for _ in breakup_chunk(Chunk.read(ReadDataStream(fh)), validate_crc=True):
                    pass
            except Exception as exc:  # noqa: BLE001 - any failure means the chunk cannot be trusted
                failed.append(f"chunk at byte {index.chunk_start_offset} ({one_line(exc)})")
    return failed


def scan(path: Path):
    """Linear, non-seeking read of an MCAP that may be cut anywhere.

    Returns ``(iterator of (schema, channel, message), state)``; ``state`` is filled while
    iterating: ``offset`` (end of the last complete record), ``reason`` (why it stopped, naming the
    chunks skipped), ``schemas``, ``channels``, ``failed_chunks`` (complete chunks that fail their CRC:
    skipped, the rest read on, as recovery keeps every message that can be trusted).

    The top-level records come from ``mcap``'s :class:`~mcap.stream_reader.StreamReader` (chunks
    emitted whole, split here with ``breakup_chunk`` and their CRC checked, so a chunk yields all its
    messages or none). It reads exactly each record's bytes from the file, so ``fh.tell()`` after a
    record is that record's end: the offset recovery keeps. A record cut short ends its read with
    an error (``EndOfFile``, the reader reading the missing padding) before anything of it is yielded.
    """
    state: dict[str, Any] = {"offset": 0, "reason": "", "schemas": {}, "channels": {}, "failed_chunks": []}

    def gen():
        try:
            fh = open(path, "rb")
        except OSError as exc:
            raise BagError(f"cannot read {path}: {one_line(exc)}") from exc
        with fh:
            if fh.read(8) != MCAP_MAGIC:
                state["reason"] = "file shorter than the magic"
                return
            state["offset"] = 8
            try:
                yield from _scan_records(fh, state)
            finally:
                if state["failed_chunks"]:
                    state["reason"] += (f"; {len(state['failed_chunks'])} chunk(s) failed their CRC check and were "
                                        f"skipped: {', '.join(state['failed_chunks'])}")

    return gen(), state


def _scan_records(fh, state: dict):
    """The scan's loop: a complete chunk that fails its CRC is skipped and named in
    ``state["failed_chunks"]``, the rest read on; a cut or corrupt record ends the scan."""
    records = StreamReader(fh, skip_magic=True, emit_chunks=True).records
    while True:
        try:
            record = next(records, None)
        except Exception as exc:  # noqa: BLE001 - a cut or corrupt record ends the scan
            state["reason"] = _stop_reason(fh, state["offset"], exc)
            return
        if record is None:
            state["reason"] = "end of file"
            return
        try:
            out = _messages_of(record, state)
        except Exception as exc:  # noqa: BLE001 - complete but corrupt: a chunk is skipped, else the scan ends
            if not isinstance(record, Chunk):
                state["reason"] = _stop_reason(fh, state["offset"], exc)
                return
            state["failed_chunks"].append(f"chunk at byte {state['offset']} ({one_line(exc)})")
            out = []
        state["offset"] = fh.tell()
        if isinstance(record, (DataEnd, Footer)):  # the summary after DataEnd only repeats the data
            state["reason"] = "footer" if isinstance(record, Footer) else "data end"
            return
        yield from out


def _messages_of(record, state: dict) -> list:
    """(schema, channel, message) of one top-level record; its schemas and channels go into ``state``."""
    out: list = []
    for rec in breakup_chunk(record, validate_crc=True) if isinstance(record, Chunk) else (record,):
        if isinstance(rec, Schema):
            state["schemas"][rec.id] = rec
        elif isinstance(rec, Channel):
            state["channels"][rec.id] = rec
        elif isinstance(rec, Message):
            ch = state["channels"].get(rec.channel_id)
            if ch is None:
                raise ValueError(f"message on unknown channel {rec.channel_id}")
            out.append((state["schemas"].get(ch.schema_id), ch, rec))
    return out


def _stop_reason(fh, offset: int, exc: BaseException) -> str:
    """Why the record starting at ``offset`` could not be read: cut short, or corrupt."""
    size = os.fstat(fh.fileno()).st_size
    if size - offset < 9:
        return "end of file" if size == offset else "truncated record header"
    fh.seek(offset)
    opcode, length = struct.unpack("<BQ", fh.read(9))
    if offset + 9 + length > size:
        return f"truncated record (opcode {opcode:#x})"
    return f"corrupt record (opcode {opcode:#x}): {one_line(exc)}"
