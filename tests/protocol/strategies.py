"""Hypothesis strategies for every message, and a comparison that allows for angle quantisation."""

from __future__ import annotations

import dataclasses
import math

from hypothesis import strategies as st

from protocol import (
    ANGLE_LIMIT_RAD,
    ClearFault,
    Config,
    Disable,
    Enable,
    FaultCode,
    Hello,
    HelloReply,
    Message,
    Nak,
    NakReason,
    Setpoint,
    State,
)

u8 = st.integers(0, 0xFF)
u16 = st.integers(0, 0xFFFF)
u32 = st.integers(0, 0xFFFFFFFF)
# Half a count of margin: an angle that rounds to ±32768 counts is outside the wire range by definition.
angle = st.floats(-ANGLE_LIMIT_RAD, ANGLE_LIMIT_RAD, allow_nan=False, allow_infinity=False)
six = st.tuples(*([angle] * 6))

messages: st.SearchStrategy[Message] = st.one_of(
    st.builds(Hello, u8, u8),
    st.builds(Config, u16, u16),
    st.just(Enable()),
    st.just(Disable()),
    st.just(ClearFault()),
    st.builds(Setpoint, six),
    st.builds(HelloReply, u8, u8, st.tuples(u8, u8, u8), u8, u8),
    st.builds(
        State, u32, u16, st.tuples(*([u16] * 6)), st.booleans(), st.booleans(),
        st.one_of(st.sampled_from(FaultCode), u8.map(FaultCode)), st.booleans(),  # adc_stale (1.1)
    ),
    st.builds(Nak, u8, u16, st.integers(1, 255).map(NakReason)),
)

HALF_COUNT_RAD = math.radians(0.005)


def assert_same_message(got: Message, want: Message) -> None:
    """Equal, except Setpoint angles, which may differ by the wire's half-resolution (0.005°)."""
    assert type(got) is type(want)
    if isinstance(got, Setpoint) and isinstance(want, Setpoint):
        assert len(got.angles) == 6
        for g, w in zip(got.angles, want.angles, strict=True):
            assert abs(g - w) <= HALF_COUNT_RAD * (1 + 1e-9), (got, want)
    else:
        assert dataclasses.astuple(got) == dataclasses.astuple(want)
