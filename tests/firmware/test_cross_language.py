"""Python's `protocol` and the C core hold each other to one wire: frames one encodes, the other decodes.

The C side is firmware/build/lib/libhexapod-core.so (the core with the recording board), loaded with ctypes.
"""

from __future__ import annotations

import ctypes
import random
from pathlib import Path

import pytest

from protocol import (
    Config,
    Decoder,
    Enable,
    Hello,
    HelloReply,
    Nak,
    NakReason,
    Setpoint,
    State,
    decode_frame,
    encode_frame,
)

MAX_WIRE = 71


class _Frame(ctypes.Structure):
    _fields_ = [("type", ctypes.c_uint8), ("seq", ctypes.c_uint16), ("payload", ctypes.c_void_p),
                ("payload_len", ctypes.c_uint8)]


@pytest.fixture(scope="module")
def lib(core_library: Path) -> ctypes.CDLL:
    c = ctypes.CDLL(str(core_library))
    c.hx_frame_encode.restype = ctypes.c_size_t
    c.hx_frame_encode.argtypes = [ctypes.c_uint8, ctypes.c_uint16, ctypes.c_char_p, ctypes.c_size_t, ctypes.c_char_p]
    c.hx_frame_decode.argtypes = [ctypes.c_char_p, ctypes.c_size_t, ctypes.POINTER(_Frame)]
    c.hx_core_rx.argtypes = [ctypes.c_void_p, ctypes.c_char_p, ctypes.c_size_t]
    c.rec_take_uart.restype = ctypes.c_size_t
    c.rec_take_uart.argtypes = [ctypes.c_char_p, ctypes.c_size_t]
    c.rec_set_time.argtypes = [ctypes.c_uint32]
    c.rec_reset.argtypes = [ctypes.c_uint32]
    return c


def _random_setpoint(rng: random.Random) -> Setpoint:
    return Setpoint(tuple(rng.randint(-9500, 9500) * 3.141592653589793 / 18000 for _ in range(6)))  # type: ignore[arg-type]


def test_c_encodes_what_python_decodes_and_back(lib: ctypes.CDLL) -> None:
    rng = random.Random(7)
    for _ in range(500):
        message = _random_setpoint(rng)
        seq = rng.randrange(65536)
        wire = encode_frame(message, seq)
        payload = message.pack()
        out = ctypes.create_string_buffer(MAX_WIRE)
        n = lib.hx_frame_encode(message.TYPE, seq, payload, len(payload), out)
        assert out.raw[:n] == wire
        buf = ctypes.create_string_buffer(wire[:-1], len(wire))
        frame = _Frame()
        assert lib.hx_frame_decode(buf, len(wire) - 1, ctypes.byref(frame)) == 0
        assert (frame.type, frame.seq, frame.payload_len) == (message.TYPE, seq, len(payload))
        assert ctypes.string_at(frame.payload, frame.payload_len) == payload
        assert decode_frame(out.raw[: n - 1]).message.pack() == payload  # angles come back quantised


def test_the_c_core_answers_python_frames_in_frames_python_reads(lib: ctypes.CDLL) -> None:
    core = ctypes.create_string_buffer(4096)  # larger than hx_core, which the library owns no copy of
    lib.rec_reset(1000)

    class _Info(ctypes.Structure):
        _fields_ = [("adc_bits", ctypes.c_uint8), ("pwm_hz", ctypes.c_uint16), ("center_us", ctypes.c_uint16 * 6),
                    ("gain", ctypes.c_int16 * 6)]

    lib.hx_core_init(core, ctypes.byref(_Info(adc_bits=12)))

    def exchange(data: bytes) -> list[object]:
        lib.hx_core_rx(core, data, len(data))
        out = ctypes.create_string_buffer(4096)
        n = lib.rec_take_uart(out, 4096)
        decoder = Decoder()
        decoder.feed(out.raw[:n])
        frames = [f.message for f in decoder]
        assert decoder.stats.errors == 0
        return frames

    assert exchange(encode_frame(Enable(), 1)) == [Nak(0x13, 1, NakReason.HELLO_REQUIRED)]
    (reply,) = exchange(b"\x00" + encode_frame(Hello(1, 1), 2))
    assert isinstance(reply, HelloReply) and (reply.major, reply.adc_bits, reply.channels) == (1, 12, 6)
    assert exchange(encode_frame(Config(100, 100), 3) + encode_frame(Enable(), 4)) == []
    sp = Setpoint((0.1, -0.2, 0.3, -0.4, 0.5, -0.6))
    assert exchange(encode_frame(sp, 5)) == []
    lib.rec_set_time(2000)
    lib.hx_core_tick(core)
    (state,) = exchange(b"")
    assert isinstance(state, State)
    assert (state.mcu_time_us, state.last_setpoint_seq, state.enabled, state.adc_stale) == (2000, 5, True, True)
    too_far = Setpoint((1.7, 0, 0, 0, 0, 0))  # 97.4 deg, beyond the hard stops
    assert exchange(encode_frame(too_far, 6)) == [Nak(0x15, 6, NakReason.OUT_OF_RANGE)]
