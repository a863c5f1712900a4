"""What the control core sends to the MCU: the one place its messages become frames (the session encodes them,
with their sequence numbers and tags) and frames go on the link.

A frame that cannot go is not an error here: a session the MCU reset cannot send (the MCU that forgot us has its
drives off already), and a link that is gone is being reconnected by the supervisor. `send` says whether it went.
"""

from __future__ import annotations

from typing import Protocol

from protocol import HostSession, Message, Prepared, ProtocolError
from service.link import LinkError

__all__ = ["LinkPort", "Outbox"]


class LinkPort(Protocol):
    """What the core needs of `service.link.Link` (tests give it an in-memory one)."""

    @property
    def is_open(self) -> bool: ...

    def write(self, data: bytes) -> None: ...

    def unread(self) -> int: ...

    def pause_until(self, when: float) -> None: ...

    def resume(self) -> None: ...


class Outbox:
    """The link and the session of the current connection, if any, as the core writes to them."""

    def __init__(self) -> None:
        self.link: LinkPort | None = None
        self.session: HostSession | None = None

    def attach(self, link: LinkPort, session: HostSession) -> None:
        self.link, self.session = link, session

    def detach(self) -> None:
        self.link = self.session = None

    @property
    def sendable(self) -> bool:
        """The link is open and its session may send (a handshake completed, the MCU not reset since)."""
        link, session = self.link, self.session
        return link is not None and session is not None and link.is_open and session.sendable

    # These run at every tick: what cannot go is told by the exception it raises (a session that cannot send, a
    # closed link), which costs nothing when none is raised, rather than by a check of each before.

    def send(self, message: Message, tag: object) -> bool:
        """Encode and write `message`; whether it went."""
        link, session = self.link, self.session
        if link is None or session is None:
            return False
        try:
            link.write(session.send(message, tag=tag))
        except (LinkError, ProtocolError):
            return False
        return True

    def prepare(self, message: Message, tag: object) -> Prepared | None:
        """`message` encoded ahead with the next sequence number (`commit` writes it); None if it could not be."""
        session = self.session
        if session is None:
            return None
        try:
            return session.prepare(message, tag=tag)
        except ProtocolError:
            return None

    def commit(self, prepared: Prepared) -> bool:
        """Write a frame `prepare` made (encoded again if another frame went meanwhile); whether it went."""
        link, session = self.link, self.session
        if link is None or session is None:
            return False
        try:
            link.write(session.commit(prepared))
        except (LinkError, ProtocolError):
            return False
        return True

    def unread(self) -> int:
        link = self.link
        return 0 if link is None else link.unread()

    def pause_until(self, when: float) -> None:
        if self.link is not None:
            self.link.pause_until(when)

    def resume(self) -> None:
        """Read what waits now: a command is never kept waiting behind a batch (`service.core.pacing`)."""
        if self.link is not None:
            self.link.resume()
