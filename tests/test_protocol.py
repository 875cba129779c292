"""Framing and codec of the serial protocol (hardware/protocol.py)."""

import struct

import numpy as np
import pytest

from hardware import protocol as P


def test_crc_check_value():
    # CRC-16/CCITT-FALSE catalogue check value
    assert P.crc16(b"123456789") == 0x29B1
    assert P.crc16(b"") == 0xFFFF


def test_frame_layout_matches_document():
    frame = P.encode_frame(0x1234, P.MessageType.PING, b"\x01\x02\x03\x04")
    assert frame[:2] == b"\xa5\x5a"
    assert frame[2] == 4
    assert frame[3:5] == b"\x34\x12"
    assert frame[5] == 0x13
    assert frame[6:10] == b"\x01\x02\x03\x04"
    assert struct.unpack("<H", frame[10:])[0] == P.crc16(frame[2:10])
    assert len(frame) == 12


def test_round_trip_all_messages():
    msgs = [P.Hello(), P.Reset(P.ResetMode.PLACE, 0.1, -0.7), P.Steer(-0.785), P.Stop(), P.Ping(7),
            P.HelloReply(1, 50000, 1000), P.Reading(12, 345, 0.25, -1.5, P.TrialStatus.RUNNING),
            P.Status(P.TrialStatus.FAULT, P.FaultCode.NO_TRIAL, 3), P.Pong(7, 99)]
    stream = b"".join(m.encode(seq) for seq, m in enumerate(msgs))
    dec = P.FrameDecoder()
    frames = dec.feed(stream)
    assert [f.seq for f in frames] == list(range(len(msgs)))
    assert [P.decode_message(f) for f in frames] == msgs
    assert dec.rejected == 0 and dec.skipped_bytes == 0


def test_byte_by_byte_feed():
    stream = P.Steer(0.5).encode(1) + P.Ping(3).encode(2)
    dec = P.FrameDecoder()
    frames = [f for b in stream for f in dec.feed(bytes([b]))]
    assert [P.decode_message(f) for f in frames] == [P.Steer(0.5), P.Ping(3)]


def test_resync_after_garbage():
    good = P.Steer(0.25).encode(5)
    garbage = b"\x00\xa5\xff\xa5\x5a\x03\x01"  # includes a false start marker
    dec = P.FrameDecoder()
    frames = dec.feed(garbage + good + b"\xa5")
    assert [P.decode_message(f) for f in frames] == [P.Steer(0.25)]
    assert dec.skipped_bytes > 0


def test_corrupted_frames_never_accepted():
    rng = np.random.default_rng(0)
    frame = bytearray(P.Reading(1, 2, 0.3, 0.4, 0).encode(9))
    dec = P.FrameDecoder()
    accepted = 0
    for _ in range(2000):
        bad = bytearray(frame)
        # flip 1..3 distinct bits anywhere after the start marker (CRC-16/CCITT
        # detects every such error: Hamming distance 4 at this length)
        for bit in rng.choice(np.arange(16, 8 * len(bad)), size=rng.integers(1, 4), replace=False):
            bad[bit // 8] ^= 1 << int(bit % 8)
        assert bad != frame
        accepted += len(dec.feed(bytes(bad)))
        dec.clear()
    assert accepted == 0
    # and a clean frame right after a corrupt one is still found
    bad = bytearray(frame)
    bad[8] ^= 0x10
    assert [f.seq for f in dec.feed(bytes(bad) + bytes(frame))] == [9]
    assert dec.crc_errors >= 1


def test_max_length_rejected():
    with pytest.raises(P.FrameTooLong):
        P.encode_frame(0, P.MessageType.PING, bytes(P.MAX_PAYLOAD + 1))
    P.encode_frame(0, P.MessageType.PING, bytes(P.MAX_PAYLOAD))  # at the limit is fine
    # a header announcing too long a payload is rejected at once, and the next frame found
    body = P.HEADER.pack(P.START, P.MAX_PAYLOAD + 1, 0, 0x13) + bytes(P.MAX_PAYLOAD + 1)
    long_frame = body + P.TRAILER.pack(P.crc16(body[2:]))
    dec = P.FrameDecoder()
    frames = dec.feed(long_frame + P.Ping(4).encode(1))
    assert [P.decode_message(f) for f in frames] == [P.Ping(4)]
    assert dec.too_long == 1


def test_bad_messages():
    with pytest.raises(P.ProtocolError, match="unknown message type 0x7f"):
        P.decode_message(P.Frame(0, 0x7F, b""))
    with pytest.raises(P.ProtocolError, match="STEER payload is 4 bytes, expected 8"):
        P.decode_message(P.Frame(0, P.MessageType.STEER, b"\0\0\0\0"))


def test_sequence_wraps():
    frame = P.Ping(1).encode(P.SEQ_MODULUS + 3)
    assert P.FrameDecoder().feed(frame)[0].seq == 3


def test_document_example_frame():
    # the worked example of docs/hardware-protocol.md, section 2
    assert P.Ping(0x04030201).encode(0x1234) == bytes.fromhex("a55a04341213010203 0457d0".replace(" ", ""))


def test_a_false_start_announcing_a_long_payload_does_not_hold_up_the_next_frame():
    # Garbage holding a start marker and a length of 31: the frame after it is
    # shorter than that, and nothing follows it on a quiet line.
    garbage = b"\x00\xa5\x5a\x1f\x07"
    good = P.HelloReply(P.VERSION, 50_000, 1000).encode(1)
    dec = P.FrameDecoder()
    assert len(garbage) - 1 + len(good) < P.HEADER.size + 31 + P.TRAILER.size
    frames = dec.feed(garbage + good)
    assert len(frames) == 1 and frames[0].seq == 1
    assert dec.skipped_bytes == len(garbage)
    # byte by byte too: the frame is found on its last byte
    dec = P.FrameDecoder()
    stream = garbage + good
    found = [len(dec.feed(bytes([b]))) for b in stream]
    assert found == [0] * (len(stream) - 1) + [1]
    # while a frame that is merely incomplete still waits for its bytes
    dec = P.FrameDecoder()
    assert dec.feed(good[:-1]) == [] and len(dec.feed(good[-1:])) == 1
