"""A dashboard panel whose button runs one long job in a background thread, one at a time."""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any


class BackgroundJob:
    """Runs ``work`` in a daemon thread when asked, refusing a second start while one runs.

    ``notify(kind, text)`` hears the refusal; ``run_now`` runs ``work`` in the calling thread
    (tests, scripts) under the same lock.
    """

    def __init__(self, work: Callable[[], Any], what: str, notify: Callable[[str, str], None]) -> None:
        self._work, self._what, self._notify = work, what, notify
        self._busy = threading.Lock()

    def start(self) -> None:
        if not self._busy.acquire(blocking=False):
            self._notify("warning", f"{self._what} is already running")
            return
        threading.Thread(target=self._run, daemon=True, name=f"stviz-{self._what.split()[-1]}").start()

    def run_now(self) -> Any:
        with self._busy:
            return self._work()

    def _run(self) -> None:
        try:
            self._work()
        finally:
            self._busy.release()
