"""Limits a request meets before any of its JSON is parsed, and the bound on concurrent solves.

A 10 MB JSON array froze the whole HTTP process for seconds while the JSON decoder and pydantic walked it; a JSON
nested 30 000 deep ends in a RecursionError inside the decoder. So `BodyLimits`, an ASGI middleware in front of
every route, refuses a body larger than ``max_body_bytes`` (413, on its Content-Length before keeping any of it,
or as soon as the streamed body passes the limit; what follows is read and dropped, within bounds, so that the
client sees the answer), and a JSON body nested deeper than `MAX_DEPTH` or with an
array or object of more than `MAX_ITEMS` items (422): a scan of the raw bytes, linear in their length, that no
parser has seen yet. Whatever passes is small enough that parsing and validating it takes tens of milliseconds at
worst (a valid body, well under one). Then the body must be one strict JSON text (`json_errors`, 422): UTF-8
without a byte-order mark, no key twice in one object (Python's decoder keeps the last, so ``{"x": 0, "x": 10}``
was x = 10), no integer too long for Python to read: what the routes' own parser would take differently, or
fail on with a 400.

`HeaderLimits` refuses a request line and header section larger than `MAX_HEADER_BYTES` with 431 (the HTTP
server's protocol refuses one it would have to buffer beyond that: `service.api.serving`).

`SolveSlots` bounds how many kinematics solves the app has in flight at once: each is work in the daemon, and a
flood of them must not queue ahead of other clients' requests there.
"""

from __future__ import annotations

import asyncio
import contextlib
import itertools
import json
import re
import sys
from collections.abc import AsyncIterator, Callable, Iterator
from typing import Any

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from service.api.errors import error_response, http_error, invalid_request

__all__ = [
    "DEFAULT_MAX_BODY_BYTES",
    "DRAIN_MAX_BYTES",
    "DRAIN_S",
    "MAX_DEPTH",
    "MAX_HEADER_BYTES",
    "MAX_ITEMS",
    "BodyLimits",
    "HeaderLimits",
    "SolveSlots",
    "header_bytes",
    "json_errors",
    "json_structure",
]

DEFAULT_MAX_BODY_BYTES = 64 * 1024
"""The default body limit (`http.max_body_bytes`): every valid body is under 1 KiB."""
MAX_DEPTH = 16
"""The deepest a JSON body may nest (arrays and objects); every valid body nests 2 deep."""
MAX_ITEMS = 64
"""The most items in one JSON array or object; every valid body has at most 6 in any."""

MAX_HEADER_BYTES = 16 * 1024
"""The largest request line and header section accepted (431 beyond it), h11's own default: the longest header of a
valid request is a bearer token, which the daemon reads up to 4 KiB of."""

# A refused request is still read, and dropped, up to this much and this long: a client that writes its whole
# request before it reads the answer (most do) would otherwise see the connection reset instead of the refusal (the
# kernel resets a connection closed with unread data). Past either bound the server closes the connection on the rest.
DRAIN_MAX_BYTES = 32 * 1024 * 1024
DRAIN_S = 2.0
# Methods whose body a route parses as JSON; a GET's body is only counted against the size limit.
_PARSED = frozenset({"POST", "PUT", "PATCH"})
# A JSON string, escapes included: its brackets and commas are text, not structure. Possessive, and the closing
# quote optional, so that a match never fails once it has started: an unterminated string ends the body, and no
# quote inside it is tried again as the start of another (which made '"\\"\\"\\...' quadratic: 7 s for 60 KB).
_STRING = re.compile(rb'"(?:[^"\\]++|\\.)*+"?', re.DOTALL)
_STRUCTURE = b"[]{},"
_NOT_STRUCTURE = bytes(b for b in range(256) if b not in _STRUCTURE)


def json_structure(body: bytes) -> tuple[int, int]:
    """How deep ``body`` nests and the most items any one of its arrays or objects holds, without parsing it.

    Malformed JSON gets an answer too (the parser refuses it later): unbalanced brackets count as far as they go.

    Args:
        body: the raw request body.

    Returns:
        (depth, items): 0 and 0 for a scalar; ``[1, [2, 3]]`` is (2, 2).
    """
    structure = _STRING.sub(b'""', body).translate(None, _NOT_STRUCTURE)
    depth = deepest = most = 0
    counts: list[int] = []
    for byte in structure:
        if byte in b"[{":
            depth += 1
            deepest = max(deepest, depth)
            counts.append(1)
        elif byte in b"]}":
            if counts:
                most = max(most, counts.pop())
            depth = max(depth - 1, 0)
        elif counts:  # a comma: one more item in the innermost open container
            counts[-1] += 1
    return deepest, max([most, *counts])


_BOM = b"\xef\xbb\xbf"
_REPEATS_LISTED = 10  # a body of 4 000 objects each naming a key twice is refused with the first ten, not 4 000
# Strings blanked to spaces of their own length, so that a position found in what is left is one in the text.
_TEXT_STRING = re.compile(r'"(?:[^"\\]++|\\.)*+"?', re.DOTALL)


class _Repeats(dict[str, Any]):
    """A decoded JSON object that named some keys more than once: `repeated` (each once, in order)."""

    repeated: tuple[str, ...] = ()


def _objects(marked: list[_Repeats]) -> Callable[[list[tuple[str, Any]]], dict[str, Any]]:
    """The decoder's ``object_pairs_hook``: a dict, as the decoder makes, or a `_Repeats`, also added to `marked`."""

    def build(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
        found = dict(pairs)
        if len(found) == len(pairs):
            return found
        seen: set[str] = set()
        again: dict[str, None] = {}
        for key, _ in pairs:
            if key in seen:
                again[key] = None
            seen.add(key)
        repeats = _Repeats(found)
        repeats.repeated = tuple(again)
        marked.append(repeats)
        return repeats

    return build


def _repeats(value: Any, path: tuple[str | int, ...] = ()) -> Iterator[tuple[tuple[str | int, ...], str]]:
    """(where, key) for each key some object of ``value`` names twice, outer objects first."""
    if isinstance(value, dict):
        for key in getattr(value, "repeated", ()):
            yield (*path, key), key
        for key, child in value.items():
            yield from _repeats(child, (*path, key))
    elif isinstance(value, list):
        for index, child in enumerate(value):
            yield from _repeats(child, (*path, index))


def _not_json(position: int, why: str) -> dict[str, Any]:
    # The entry FastAPI makes of a body its decoder refuses, so that every malformed body reads the same.
    return {"loc": ["body", position], "msg": "JSON decode error", "type": "json_invalid", "ctx": {"error": why}}


def _long_integer(text: str) -> tuple[int, int]:
    """(position, digits) of the first integer of ``text`` too long for Python to read; (0, 0) if none is found."""
    limit = sys.get_int_max_str_digits()
    blanked = _TEXT_STRING.sub(lambda m: " " * len(m.group()), text)
    match = re.search(rf"-?\d{{{limit + 1},}}(?![.\deE])", blanked) if limit else None
    return (match.start(), len(match.group().lstrip("-"))) if match else (0, 0)


def json_errors(body: bytes) -> list[dict[str, Any]]:
    """What keeps ``body`` from being one strict JSON text (RFC 8259), as `invalid_request` entries; [] if nothing.

    Python's decoder, which the routes parse with, takes a byte-order mark (it guesses the encoding from the bytes),
    keeps the last of a key named twice, and fails on invalid UTF-8 or an integer of more than
    `sys.get_int_max_str_digits` digits with errors that are no JSON error (a 400): here each is refused as any
    malformed JSON is, with the position, and a repeated key with where it is.

    Args:
        body: the request body, within the size, depth and item limits already (the decoder recurses).

    Returns:
        ``{"loc": ["body", position], "type": "json_invalid", "ctx": {"error": why}, ...}`` for a body that is not
        JSON (position in characters), else one ``{"loc": ["body", *path, key], "type": "json_duplicate_key", ...}``
        for each repeated key (the first ten, outer objects first); [] for a body the routes may parse.
    """
    if body.startswith(_BOM):
        return [_not_json(0, "the body begins with a UTF-8 byte-order mark (EF BB BF), which is not JSON "
                             "(RFC 8259, section 8.1): send the body without it")]
    try:
        text = body.decode("utf-8")
    except UnicodeDecodeError as exc:
        where = len(body[:exc.start].decode("utf-8"))
        return [_not_json(where, f"byte 0x{body[exc.start]:02x} at byte {exc.start} is not UTF-8, and JSON "
                                 "text is UTF-8 (RFC 8259, section 8.1)")]
    marked: list[_Repeats] = []
    try:
        value = json.loads(text, object_pairs_hook=_objects(marked))
    except json.JSONDecodeError as exc:
        return [_not_json(exc.pos, exc.msg)]
    except ValueError as exc:  # the one other error the decoder raises: an integer longer than Python reads
        position, digits = _long_integer(text)
        why = f"an integer of {digits} digits; at most {sys.get_int_max_str_digits()} are read" if digits else str(exc)
        return [_not_json(position, why)]
    if not marked:
        return []  # the common case: no walk over what was decoded
    return [
        {"loc": ["body", *path], "msg": f"duplicate key {key!r}: an object may name each key once",
         "type": "json_duplicate_key", "ctx": {"key": key}}
        for path, key in itertools.islice(_repeats(value), _REPEATS_LISTED)
    ]


class BodyLimits:
    """ASGI middleware: the body size, nesting and item limits, checked before the app sees the request.

    Args:
        app: the app behind it.
        max_body_bytes: the largest body accepted; larger ones are answered 413 ``too_large``.
        max_depth: the deepest nesting of a JSON body to a parsing method (POST, PUT, PATCH); deeper is 422
            ``too_deep``.
        max_items: the most items in one array or object of such a body; more is 422 ``too_many_items``.
    """

    def __init__(
        self, app: ASGIApp, *, max_body_bytes: int = DEFAULT_MAX_BODY_BYTES, max_depth: int = MAX_DEPTH,
        max_items: int = MAX_ITEMS,
    ) -> None:
        if max_body_bytes < 1:
            raise ValueError(f"max_body_bytes must be at least 1, got {max_body_bytes}")
        self.app = app
        self.max_body_bytes = max_body_bytes
        self.max_depth = max_depth
        self.max_items = max_items

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        declared = _content_length(scope)
        if declared is not None and declared > self.max_body_bytes:
            # Refused on what the client says it will send: none of it is kept.
            await self._too_large(scope, receive, send, drain=declared <= DRAIN_MAX_BYTES)
            return
        chunks: list[bytes] = []
        size = 0
        while True:
            message = await receive()
            if message["type"] != "http.request":  # the client went away: nothing to answer
                return
            chunk = message.get("body", b"")
            size += len(chunk)
            if size > self.max_body_bytes:
                await self._too_large(scope, receive, send, drain=message.get("more_body", False))
                return
            chunks.append(chunk)
            if not message.get("more_body", False):
                break
        body = b"".join(chunks)
        if body and scope.get("method") in _PARSED:
            depth, items = json_structure(body)
            if depth > self.max_depth:
                await error_response(
                    422, "too_deep", f"the JSON body nests {depth} deep; at most {self.max_depth} allowed",
                    limit=self.max_depth,
                )(scope, receive, send)
                return
            if items > self.max_items:
                await error_response(
                    422, "too_many_items",
                    f"an array or object of the JSON body has {items} items; at most {self.max_items} allowed",
                    limit=self.max_items,
                )(scope, receive, send)
                return
            # Only now, within the depth and item limits, is the body decoded (the decoder recurses).
            errors = json_errors(body)
            if errors:
                await invalid_request(errors)(scope, receive, send)
                return
        await self.app(scope, _replay(body, receive), send)

    async def _too_large(self, scope: Scope, receive: Receive, send: Send, *, drain: bool) -> None:
        if drain:
            await _drain(receive)
        # Connection: close: whatever of the body is left unread is not taken for the next request.
        await error_response(
            413, "too_large", f"the request body is larger than {self.max_body_bytes} bytes",
            headers={"Connection": "close"}, limit=self.max_body_bytes,
        )(scope, receive, send)


async def _drain(receive: Receive) -> None:
    """Read and drop the rest of the request body, within `DRAIN_MAX_BYTES` and `DRAIN_S`."""
    drained = 0
    try:
        async with asyncio.timeout(DRAIN_S):
            while drained <= DRAIN_MAX_BYTES:
                message = await receive()
                if message["type"] != "http.request" or not message.get("more_body", False):
                    return
                drained += len(message.get("body", b""))
    except TimeoutError:
        return


def _content_length(scope: Scope) -> int | None:
    for name, value in scope.get("headers", ()):
        if name == b"content-length":
            try:
                return int(value)
            except ValueError:
                return None  # the server refuses a malformed one itself
    return None


def _replay(body: bytes, receive: Receive) -> Receive:
    """A receive that gives the app the body read already, then whatever the client sends next (a disconnect)."""
    sent = False

    async def replay() -> Message:
        nonlocal sent
        if not sent:
            sent = True
            return {"type": "http.request", "body": body, "more_body": False}
        return await receive()

    return replay


def header_bytes(scope: Scope) -> int:
    """The size of the request line and header section of the request ``scope``, as sent (give or take the
    whitespace around header values, which the server dropped)."""
    query = scope.get("query_string", b"")
    line = len(scope.get("method", "")) + 1 + len(scope.get("raw_path") or b"") + (len(query) + 1 if query else 0)
    line += len(" HTTP/1.1\r\n")
    return line + sum(len(name) + len(value) + 4 for name, value in scope.get("headers", ())) + 2


class HeaderLimits:
    """ASGI middleware: 431 ``headers_too_large`` for a request line and header section over ``max_bytes``.

    The HTTP server's protocol refuses a header section it would have to buffer beyond the same bound before it
    is complete; one that arrives whole in fewer reads reaches the app, and is refused here, so that the limit
    does not depend on how the bytes were split on the wire.

    Args:
        app: the app behind it.
        max_bytes: the largest request line and header section accepted.
    """

    def __init__(self, app: ASGIApp, *, max_bytes: int = MAX_HEADER_BYTES) -> None:
        self.app = app
        self.max_bytes = max_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        size = header_bytes(scope) if scope["type"] == "http" else 0
        if size <= self.max_bytes:
            await self.app(scope, receive, send)
            return
        declared = _content_length(scope)
        if declared is None or declared <= DRAIN_MAX_BYTES:
            await _drain(receive)  # the body, if any: read and dropped, so that the client sees the answer
        await error_response(
            431, "headers_too_large",
            f"the request line and headers are {size} bytes; at most {self.max_bytes} are read",
            headers={"Connection": "close"}, limit=self.max_bytes,
        )(scope, receive, send)


class SolveSlots:
    """At most ``slots`` solves at once; a request that finds none free within ``wait_s`` is answered 503.

    Args:
        slots: how many solves may be in flight together.
        wait_s: how long a request waits for one before it is refused ``busy``.
    """

    def __init__(self, slots: int = 4, wait_s: float = 1.0) -> None:
        self.slots = slots
        self.wait_s = wait_s
        self._semaphore = asyncio.Semaphore(slots)

    @contextlib.asynccontextmanager
    async def held(self) -> AsyncIterator[None]:
        """Hold a slot for the block.

        Raises:
            HTTPException: 503 ``busy`` (with Retry-After) when no slot came free in time.
        """
        try:
            async with asyncio.timeout(self.wait_s):
                await self._semaphore.acquire()
        except TimeoutError:
            raise http_error(
                503, "busy", f"{self.slots} kinematics solves are in flight already; try again shortly",
                headers={"Retry-After": "1"},
            ) from None
        try:
            yield
        finally:
            self._semaphore.release()
