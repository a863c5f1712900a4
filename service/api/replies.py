"""The replies to requests across the daemon's channels: requests awaiting theirs (`Pending`), and an exception
as it crosses to the HTTP process (`pack_exception`, `unpack_exception`).

Exceptions cross as (class, args, attributes), rebuilt without calling ``__init__``, and only of classes the HTTP
process has loaded anyway: `Refusal` (every refusal, made one in the daemon), builtins, and for any other a
`RemoteError` (or a RuntimeError) naming it: unpickling, say, a `service.model` class would import numpy. Both
channels use `Pending`: calls on the main one (`service.api.wire`), state reads on the snapshot one
(`service.api.snapshots`).
"""

from __future__ import annotations

import asyncio
import itertools
from typing import Any

from service.api.contract import Refusal, RemoteError

__all__ = ["PackedException", "Pending", "pack_exception", "unpack_exception"]

PackedException = tuple[type[BaseException], tuple[Any, ...], dict[str, Any]]

# Exceptions of these packages are ours: one that is no `Refusal` crosses as a `RemoteError` with its name.
_OUR_PACKAGES = ("kinematics", "protocol", "service")
_PLAIN = (str, int, float, bool, bytes, type(None))


def pack_exception(exc: BaseException) -> PackedException:
    """(class, args, attributes) of ``exc``, of a class the HTTP process can unpickle without importing anything.

    A `Refusal` (plain data by construction) and a builtin exception cross as they are, a builtin's arguments
    as their str unless plain; one of our other classes becomes a `RemoteError` with its name, another package's
    a RuntimeError naming it (both the REST layer's 500).
    """
    cls = type(exc)
    if isinstance(exc, Refusal | RemoteError):
        return cls, exc.args, dict(vars(exc))
    if cls.__module__ == "builtins":
        # The exact types: a numpy float is a float, and would pickle as numpy's.
        return cls, tuple(a if type(a) in _PLAIN else str(a) for a in exc.args), {}
    if cls.__module__.split(".")[0] in _OUR_PACKAGES and "<locals>" not in cls.__qualname__:
        return RemoteError, (str(exc),), {"kind": cls.__name__}
    return RuntimeError, (f"{cls.__module__}.{cls.__qualname__}: {exc}",), {}


def unpack_exception(packed: PackedException) -> BaseException:
    cls, args, attrs = packed
    exc = cls.__new__(cls, *args)
    exc.args = args
    vars(exc).update(attrs)
    return exc


class Pending:
    """Requests awaiting their reply, by number: calls on this channel, and state reads on the snapshot one."""

    def __init__(self) -> None:
        self._ids = itertools.count()
        self._futures: dict[int, asyncio.Future[Any]] = {}

    def add(self) -> tuple[int, asyncio.Future[Any]]:
        request_id = next(self._ids)
        future: asyncio.Future[Any] = asyncio.get_running_loop().create_future()
        self._futures[request_id] = future
        return request_id, future

    def take(self, request_id: int) -> asyncio.Future[Any] | None:
        """The future still waiting for reply ``request_id``, no longer kept; None if that request has ended."""
        future = self._futures.pop(request_id, None)
        return None if future is None or future.done() else future

    def discard(self, request_id: int) -> None:
        self._futures.pop(request_id, None)

    def fail_all(self, exc: BaseException) -> None:
        for future in self._futures.values():
            if not future.done():
                future.set_exception(exc)
        self._futures.clear()
