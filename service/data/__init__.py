"""Package data shipped with the daemon (the default calibration of the simulated STM32)."""

__all__: list[str] = []
