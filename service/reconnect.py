"""Reconnect with exponential backoff, kept apart from the control loop that uses it."""

from __future__ import annotations

import random
from dataclasses import dataclass, field

__all__ = ["Backoff"]


@dataclass
class Backoff:
    """Delays that double from `minimum` to `maximum`, with jitter so that many daemons do not retry in step.

    `reset()` after a connection that worked, so the next outage starts from the short delay again.
    """

    minimum: float = 0.2
    maximum: float = 5.0
    factor: float = 2.0
    jitter: float = 0.1
    attempts: int = 0
    _rng: random.Random = field(default_factory=random.Random, repr=False)

    def __post_init__(self) -> None:
        if not 0 < self.minimum <= self.maximum:
            raise ValueError(f"backoff: need 0 < minimum ({self.minimum}) <= maximum ({self.maximum})")

    def next_delay(self) -> float:
        base = min(self.maximum, self.minimum * self.factor**self.attempts)
        self.attempts += 1
        return base * (1.0 + self._rng.uniform(-self.jitter, self.jitter))

    def reset(self) -> None:
        self.attempts = 0
