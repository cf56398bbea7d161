"""The byte layout of the state messages driftlab writes, shared by the writer
(``simulate.recording.PayloadEncoder``) and the reader's fast path
(``analyze.recordings._Decoder``): an MCAP message record whose payload is a protobuf
message of N doubles numbered 1..N, every field present. Such a record has a fixed size,
so a block of them is one numpy structured array: the constant bytes (opcode, record
length, channel id, the fields' tags) are the same in every record, and only the
sequence number, the two times and the doubles differ.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

import numpy as np

OPCODE_MESSAGE = 0x05
MESSAGE_HEADER = 1 + 8 + 2 + 4 + 8 + 8  # opcode, length, channel id, sequence, log time, publish time
HEADER_FIELDS = {"sequence": ("<u4", 11), "log_time": ("<u8", 15), "publish_time": ("<u8", 23)}
FIXED64 = 1  # protobuf's wire type of a double


def varint(value: int) -> bytes:
    """``value`` as a protobuf base-128 varint."""
    out = bytearray()
    while True:
        byte, value = value & 0x7F, value >> 7
        out.append(byte | (0x80 if value else 0))
        if not value:
            return bytes(out)


@dataclass(frozen=True)
class FixedLayout:
    """The record of ``field_count`` doubles on ``channel_id``."""

    record_size: int
    offsets: tuple[int, ...]  # of each double in the record
    template: np.ndarray  # uint8: the constant bytes, zeros elsewhere
    constant: np.ndarray  # bool: which bytes of the template are constant

    @property
    def payload_size(self) -> int:
        return self.record_size - MESSAGE_HEADER


def fixed_layout(field_count: int, channel_id: int) -> FixedLayout:
    tags = [varint((number << 3) | FIXED64) for number in range(1, field_count + 1)]
    offsets, position = [], MESSAGE_HEADER
    for tag in tags:
        offsets.append(position + len(tag))
        position += len(tag) + 8
    template, constant = np.zeros(position, dtype=np.uint8), np.zeros(position, dtype=bool)
    template[:11] = np.frombuffer(struct.pack("<BQH", OPCODE_MESSAGE, position - 9, channel_id), np.uint8)
    constant[:11] = True
    for tag, offset in zip(tags, offsets):
        template[offset - len(tag):offset] = np.frombuffer(tag, dtype=np.uint8)
        constant[offset - len(tag):offset] = True
    return FixedLayout(position, tuple(offsets), template, constant)
