"""The context-manager protocol of everything that holds a socket or a process: ``with`` closes it.

Classes define ``close`` (idempotent) and inherit ``__enter__`` / ``__exit__`` from :class:`Closing`.
"""

from __future__ import annotations

from types import TracebackType
from typing import Self


class Closing:
    """Mixin: ``with obj:`` returns ``obj`` and calls ``obj.close()`` at the end, exception or not."""

    def close(self) -> None:
        raise NotImplementedError

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()
