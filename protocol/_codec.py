"""Pick a wire mode by name, so a link's configuration can say ``binary`` or ``text``."""

from __future__ import annotations

from protocol._binary import Decoder, Encoder
from protocol._errors import UnknownCodecError
from protocol._text import TextDecoder, TextEncoder

__all__ = ["CODECS", "codec"]

CODECS: tuple[str, ...] = ("binary", "text")


def codec(name: str) -> tuple[Decoder | TextDecoder, Encoder | TextEncoder]:
    """Return a fresh ``(decoder, encoder)`` pair for wire mode ``name`` (``"binary"`` or ``"text"``).

    Raises:
        UnknownCodecError: ``name`` is not one of :data:`CODECS` (also a ValueError).
    """
    if name == "binary":
        return Decoder(), Encoder()
    if name == "text":
        return TextDecoder(), TextEncoder()
    raise UnknownCodecError(name, CODECS)
