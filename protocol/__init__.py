"""Sans-IO wire protocol between the host and the STM32: bytes in, messages out."""

__all__: list[str] = []
