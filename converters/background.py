"""A background thread for file writes, shared by the simulator and the converters."""
from __future__ import annotations

import collections
from concurrent.futures import ThreadPoolExecutor


class BackgroundWriter:
    """Runs file writes on one worker thread (file I/O, cv2's PNG encoder and numpy copies release the GIL, so they
    overlap the caller's next frame). At most ``backlog`` writes wait; the first failure is raised by a later
    ``submit`` or on leaving the ``with`` block, which waits for every write."""

    def __init__(self, backlog: int = 8):
        self._pool = ThreadPoolExecutor(1, thread_name_prefix="file-writer")
        self._pending: collections.deque = collections.deque()
        self._backlog = backlog

    def submit(self, function, *args) -> None:
        self._pending.append(self._pool.submit(function, *args))
        while self._pending and (len(self._pending) > self._backlog or self._pending[0].done()):
            self._pending.popleft().result()

    def __enter__(self) -> "BackgroundWriter":
        return self

    def __exit__(self, exc_type, *_) -> None:
        if exc_type is not None:             # failing already: drop what has not started
            for future in self._pending:
                future.cancel()
        self._pool.shutdown(wait=True)
        while exc_type is None and self._pending:
            self._pending.popleft().result()
