"""`service.link.Link` over a real TCP connection on loopback: what it writes, decoded at the far end.

The control loop encodes the next tick's SETPOINT ahead (`encode_next`) and writes it later (`send_encoded`); a frame
sent in between must not leave the wire with two frames of one sequence number.
"""

from __future__ import annotations

import asyncio
from collections.abc import AsyncIterator

import pytest

from protocol import Decoder, Disable, Frame, Setpoint
from service.link import Link

ANGLES = (0.1, -0.2, 0.3, -0.4, 0.5, -0.6)


@pytest.fixture
async def wire() -> AsyncIterator[tuple[Link, asyncio.Queue[bytes]]]:
    received: asyncio.Queue[bytes] = asyncio.Queue()

    async def on_client(reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        while data := await reader.read(4096):
            received.put_nowait(data)
        writer.close()

    server = await asyncio.start_server(on_client, "127.0.0.1", 0)
    port = server.sockets[0].getsockname()[1]
    link = Link(f"socket://127.0.0.1:{port}", baud=0, codec_name="binary",
                on_frame=lambda frame, t: None, on_lost=lambda exc: None)
    await link.open()
    try:
        yield link, received
    finally:
        link.close()
        server.close()
        await server.wait_closed()


async def frames(received: asyncio.Queue[bytes], count: int) -> list[Frame]:
    decoder = Decoder()
    out: list[Frame] = []
    async with asyncio.timeout(5.0):
        while len(out) < count:
            decoder.feed(await received.get())
            out.extend(decoder)
    return out


async def test_a_frame_encoded_ahead_goes_out_as_send_would_write_it(wire: tuple[Link, asyncio.Queue[bytes]]) -> None:
    link, received = wire
    link.send(Disable())
    encoded = link.encode_next(Setpoint(ANGLES))
    assert link.send_encoded(encoded, Setpoint(ANGLES)) == encoded[0] == 1
    link.send(Disable())
    got = await frames(received, 3)
    assert [f.seq for f in got] == [0, 1, 2]
    message = got[1].message
    assert isinstance(message, Setpoint) and message.angles == pytest.approx(ANGLES, abs=1e-4)  # 0.01° on the wire
    assert link.counters.frames_tx == 3


async def test_a_frame_sent_in_between_makes_the_early_encoding_stale(
    wire: tuple[Link, asyncio.Queue[bytes]],
) -> None:
    link, received = wire
    encoded = link.encode_next(Setpoint(ANGLES))  # seq 0, ahead of time
    link.send(Disable())  # takes seq 0
    assert link.send_encoded(encoded, Setpoint(ANGLES)) == 1  # encoded afresh
    got = await frames(received, 2)
    assert [(f.seq, type(f.message).__name__) for f in got] == [(0, "Disable"), (1, "Setpoint")]
