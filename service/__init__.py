"""Everything that does I/O: link, control loop, trajectories, Zenoh, REST, CLI and the simulated STM32."""

__all__: list[str] = []
