"""What the MAVLink inspector reads: recent messages of every type, and the vehicle's parameters.

`MessageLog` keeps, per message type, the last ``keep`` decoded messages with their arrival time
(this computer's clock), so any numeric field of any type can be plotted (`MessageLog.series`);
`numeric_fields` names the fields of a message that can be. `ParameterTable` collects PARAM_VALUE
answers (read-only: stviz never sets a parameter); the list is requested only when a user asks
(`stviz.mavlink.link.MavlinkLink.request_parameters`).

Both are used under the link's lock by its I/O thread (writes) and the dashboard (reads).
"""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["KEEP_PER_TYPE", "MessageLog", "ParameterTable", "numeric_fields"]

KEEP_PER_TYPE = 3000  # a minute of a 50 Hz stream


def numeric_fields(msg: Any) -> list[str]:
    """The fields of a pymavlink message that hold one number (not text, not an array)."""
    out = []
    for name in msg.get_fieldnames():
        v = getattr(msg, name, None)
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            out.append(name)
    return out


class MessageLog:
    """The last ``keep`` messages of every type, each with its arrival time (s, Unix)."""

    def __init__(self, keep: int = KEEP_PER_TYPE) -> None:
        self.keep = int(keep)
        self._by_type: dict[str, deque[tuple[float, Any]]] = {}

    def add(self, t_unix: float, msg: Any) -> None:
        mtype = msg.get_type()
        dq = self._by_type.get(mtype)
        if dq is None:
            dq = self._by_type[mtype] = deque(maxlen=self.keep)
        dq.append((t_unix, msg))

    def types(self) -> list[str]:
        return sorted(self._by_type)

    def fields(self, mtype: str) -> list[str]:
        dq = self._by_type.get(mtype)
        return numeric_fields(dq[-1][1]) if dq else []

    def series(self, mtype: str, field: str) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(arrival times, values) of ``mtype.field`` over the messages kept; empty if none."""
        dq = self._by_type.get(mtype)
        if not dq:
            return np.empty(0), np.empty(0)
        rows = [(t, getattr(m, field, None)) for t, m in dq]
        rows = [(t, v) for t, v in rows if isinstance(v, (int, float))]
        if not rows:
            return np.empty(0), np.empty(0)
        a = np.asarray(rows, dtype=float)
        return a[:, 0], a[:, 1]


class ParameterTable:
    """PARAM_VALUE answers of one system: name -> value, and the count the vehicle announced."""

    def __init__(self) -> None:
        self.values: dict[str, float] = {}
        self.count: int | None = None

    def add(self, msg: Any) -> None:
        name = str(msg.param_id).rstrip("\0")
        if name:
            self.values[name] = float(msg.param_value)
        self.count = int(msg.param_count)
