"""The serial robot protocol: frames, messages and their byte layout.

``docs/hardware-protocol.md`` is the specification a firmware author works
from; this module is its one implementation on the host side and in the
emulator (``hardware.emulator``). Layout of one frame, all integers
little-endian::

    offset  size  field
    0       2     start marker 0xA5 0x5A
    2       1     length N of the payload, 0..MAX_PAYLOAD
    3       2     sequence number, u16
    5       1     message type
    6       N     payload
    6+N     2     CRC-16/CCITT-FALSE of bytes 2 .. 5+N (length to payload end)

:class:`FrameDecoder` finds frames in a byte stream: garbage and frames that
fail their CRC or announce a payload longer than ``MAX_PAYLOAD`` are skipped
and the decoder resynchronizes at the next start marker. A start marker whose
frame is not complete yet is skipped too when a complete valid frame follows
it within the bytes received, so a false marker in garbage does not hold up
the frames after it. It never returns a frame whose CRC does not match.
"""

from __future__ import annotations

import binascii
import dataclasses
import enum
import struct
from dataclasses import dataclass
from typing import ClassVar


VERSION = 1
"""Protocol version; both ends must speak the same one (HELLO handshake)."""
START = b"\xa5\x5a"
MAX_PAYLOAD = 32
"""Longest payload a frame may carry, bytes; longer frames are rejected."""
HEADER = struct.Struct("<2sBHB")  # start, length, sequence, type
TRAILER = struct.Struct("<H")  # crc
MAX_FRAME = HEADER.size + MAX_PAYLOAD + TRAILER.size
SEQ_MODULUS = 1 << 16

def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no final
    xor); ``crc16(b"123456789") == 0x29B1``. The standard library's
    ``binascii.crc_hqx`` computes exactly this CRC from initial value 0xFFFF."""
    return binascii.crc_hqx(data, 0xFFFF)


class ProtocolError(ValueError):
    """A message that cannot be built or understood."""


class FrameTooLong(ProtocolError):
    """A payload longer than ``MAX_PAYLOAD``."""


class MessageType(enum.IntEnum):
    # host -> robot
    HELLO = 0x01
    RESET = 0x10
    STEER = 0x11
    STOP = 0x12
    PING = 0x13
    # robot -> host (high bit set)
    HELLO_REPLY = 0x81
    READING = 0x90
    STATUS = 0x91
    PONG = 0x93


class TrialStatus(enum.IntEnum):
    """How the robot's trial stands; codes 0-2 equal ``icarl.robot.Outcome``."""

    RUNNING = 0
    SUCCESS = 1
    FAILURE = 2
    FAULT = 3
    IDLE = 4


class FaultCode(enum.IntEnum):
    NONE = 0
    NO_TRIAL = 1
    """STEER while no trial is running (before RESET, after the trial ended, after STOP)."""
    BAD_REQUEST = 2
    """Unknown message type, a payload of the wrong length, or a RESET mode other than 0 and 1."""
    POSITIONING_FAILED = 3
    """RESET could not place the robot at the requested initial conditions."""
    SENSOR = 4
    """A reading could not be taken (sensor fault, simulated physics diverged)."""
    MOTOR = 5
    """The drive or steering could not carry out the command."""


class ResetMode(enum.IntEnum):
    PLACE = 0
    """Start the trial from the hitch and goal angle in the message."""
    SELF_POSITION = 1
    """The robot positions itself; the angles in the message are ignored."""


@dataclass(frozen=True)
class Frame:
    seq: int
    type: int
    payload: bytes


def encode_frame(seq: int, type_: int, payload: bytes) -> bytes:
    """The bytes of one frame; raises :class:`FrameTooLong`."""
    if len(payload) > MAX_PAYLOAD:
        raise FrameTooLong(f"payload of {len(payload)} bytes exceeds the maximum of {MAX_PAYLOAD}")
    body = HEADER.pack(START, len(payload), seq % SEQ_MODULUS, type_) + payload
    return body + TRAILER.pack(crc16(body[2:]))


_SHORT, _TOO_LONG, _BAD_CRC = -1, -2, -3
"""What :func:`_frame_end` finds where no frame is."""


def _frame_end(buf: bytearray, i: int) -> int:
    """Where the frame whose start marker is at ``buf[i]`` ends (past its
    CRC), or why none does: :data:`_SHORT` (``buf`` ends first),
    :data:`_TOO_LONG` (it announces more than ``MAX_PAYLOAD`` bytes) or
    :data:`_BAD_CRC`."""
    if len(buf) - i < HEADER.size:
        return _SHORT
    length = buf[i + 2]
    if length > MAX_PAYLOAD:
        return _TOO_LONG
    end = i + HEADER.size + length
    if len(buf) < end + TRAILER.size:
        return _SHORT
    (check,) = TRAILER.unpack_from(buf, end)
    return end + TRAILER.size if crc16(buf[i + 2:end]) == check else _BAD_CRC


class FrameDecoder:
    """Incremental frame finder with counters of what it rejected."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self.frames = 0
        self.crc_errors = 0
        self.too_long = 0
        self.skipped_bytes = 0

    def discard_partial(self) -> None:
        """Forget the bytes of a frame not yet complete (counted as skipped)."""
        self.skipped_bytes += len(self._buf)
        self._buf.clear()

    def feed(self, data: bytes) -> list[Frame]:
        """Add received bytes; return the complete, CRC-valid frames in them."""
        self._buf += data
        out: list[Frame] = []
        buf = self._buf
        while True:
            i = buf.find(START)
            if i < 0:
                # keep a trailing first marker byte: the second may follow
                keep = 1 if buf[-1:] == START[:1] else 0
                self.skipped_bytes += len(buf) - keep
                del buf[: len(buf) - keep]
                break
            if i:
                self.skipped_bytes += i
                del buf[:i]
            end = _frame_end(buf, 0)
            if end == _TOO_LONG:
                self.too_long += 1
                self._drop_marker()
                continue
            if end == _SHORT:
                later = self._whole_frame_after_start(buf)
                if later is None:
                    break
                # the marker here began no frame (its announced length reaches past a whole valid
                # one): waiting for that length would hold the valid frame until more bytes came
                self.skipped_bytes += later
                del buf[:later]
                continue
            if end == _BAD_CRC:
                self.crc_errors += 1
                self._drop_marker()
                continue
            _, _, seq, type_ = HEADER.unpack_from(buf)
            out.append(Frame(seq, type_, bytes(buf[HEADER.size:end - TRAILER.size])))
            self.frames += 1
            del buf[:end]
        return out

    @staticmethod
    def _whole_frame_after_start(buf: bytearray) -> int | None:
        """Where in ``buf`` the first complete, CRC-valid frame after its
        first byte begins, or ``None``. (A valid frame inside a frame still
        arriving would take a CRC match by chance, odds of 1 in 65536, on
        bytes that hold a start marker where a payload is.)"""
        i = buf.find(START, 1)
        while i >= 0 and len(buf) - i >= HEADER.size + TRAILER.size:  # (later markers have fewer bytes still)
            if _frame_end(buf, i) > 0:
                return i
            i = buf.find(START, i + 1)
        return None

    def _drop_marker(self) -> None:
        # skip this start marker only: a real frame may begin inside the bad one
        self.skipped_bytes += 1
        del self._buf[:1]

    @property
    def rejected(self) -> int:
        return self.crc_errors + self.too_long

    def clear(self) -> None:
        self.skipped_bytes += len(self._buf)
        self._buf.clear()


# -- messages ---------------------------------------------------------------


@dataclass(frozen=True)
class Message:
    TYPE: ClassVar[MessageType]
    LAYOUT: ClassVar[struct.Struct]

    def payload(self) -> bytes:
        return self.LAYOUT.pack(*(getattr(self, f.name) for f in dataclasses.fields(self)))

    def encode(self, seq: int) -> bytes:
        return encode_frame(seq, self.TYPE, self.payload())


@dataclass(frozen=True)
class Hello(Message):
    TYPE = MessageType.HELLO
    LAYOUT = struct.Struct("<B")
    version: int = VERSION


@dataclass(frozen=True)
class Reset(Message):
    TYPE = MessageType.RESET
    LAYOUT = struct.Struct("<Bdd")
    mode: int
    hitch_angle: float
    goal_angle: float


@dataclass(frozen=True)
class Steer(Message):
    TYPE = MessageType.STEER
    LAYOUT = struct.Struct("<d")
    steering_angle: float


@dataclass(frozen=True)
class Stop(Message):
    TYPE = MessageType.STOP
    LAYOUT = struct.Struct("<")


@dataclass(frozen=True)
class Ping(Message):
    TYPE = MessageType.PING
    LAYOUT = struct.Struct("<I")
    nonce: int


@dataclass(frozen=True)
class HelloReply(Message):
    TYPE = MessageType.HELLO_REPLY
    LAYOUT = struct.Struct("<BIH")
    version: int
    control_period_us: int
    max_steps: int


@dataclass(frozen=True)
class Reading(Message):
    TYPE = MessageType.READING
    LAYOUT = struct.Struct("<HIddB")
    step: int
    timestamp_ms: int
    hitch_angle: float
    goal_angle: float
    status: int


@dataclass(frozen=True)
class Status(Message):
    TYPE = MessageType.STATUS
    LAYOUT = struct.Struct("<BBH")
    status: int
    fault: int
    step: int


@dataclass(frozen=True)
class Pong(Message):
    TYPE = MessageType.PONG
    LAYOUT = struct.Struct("<II")
    nonce: int
    timestamp_ms: int


MESSAGES: dict[int, type[Message]] = {
    cls.TYPE: cls for cls in (Hello, Reset, Steer, Stop, Ping, HelloReply, Reading, Status, Pong)
}


def hello_version(frame: Frame) -> int | None:
    """The version a HELLO_REPLY frame carries, read from its first payload
    byte, which is the version in every version of the protocol (the rest
    of the layout may differ); ``None`` for any other frame."""
    if frame.type != MessageType.HELLO_REPLY or not frame.payload:
        return None
    return frame.payload[0]


def decode_message(frame: Frame) -> Message:
    """The message in ``frame``; raises :class:`ProtocolError` for an unknown
    type or a payload of the wrong length."""
    cls = MESSAGES.get(frame.type)
    if cls is None:
        raise ProtocolError(f"unknown message type 0x{frame.type:02x}")
    if len(frame.payload) != cls.LAYOUT.size:
        raise ProtocolError(
            f"{cls.TYPE.name} payload is {len(frame.payload)} bytes, expected {cls.LAYOUT.size}"
        )
    return cls(*cls.LAYOUT.unpack(frame.payload))
