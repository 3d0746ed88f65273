"""The ``Bus`` interface: publish bytes on a key, subscribe by pattern, close."""

from __future__ import annotations

import abc
from collections.abc import Callable
from types import TracebackType

Handler = Callable[[str, bytes], None]
"""Called with (key, payload) for every sample matching a subscription."""


class Subscription(abc.ABC):
    """A live subscription; ``close`` stops delivery (idempotent)."""

    @abc.abstractmethod
    def close(self) -> None:
        """Stop delivering to this subscription."""


class Bus(abc.ABC):
    """Publish/subscribe of opaque bytes on key expressions; context-managed.

    ``synchronous`` buses deliver every publish to its subscribers before ``publish`` returns
    (nothing is in flight afterwards); others (zenoh) deliver from their own threads.
    """

    synchronous: bool = False

    @abc.abstractmethod
    def publish(self, key: str, payload: bytes) -> None:
        """Send ``payload`` on ``key`` (a concrete key, no wildcards)."""

    @abc.abstractmethod
    def subscribe(self, pattern: str, handler: Handler) -> Subscription:
        """Call ``handler(key, payload)`` for every sample whose key matches ``pattern``."""

    @abc.abstractmethod
    def close(self) -> None:
        """Release everything; further publishes raise ``BusClosedError`` (idempotent)."""

    def __enter__(self) -> Bus:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


class BusClosedError(RuntimeError):
    """Publish or subscribe on a closed bus."""
