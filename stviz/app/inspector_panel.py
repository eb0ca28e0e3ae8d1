"""The MAVLink inspector: every message type with its rate, any numeric field plotted, parameters.

The same panel serves the live mirror (`LinkSource`: a `stviz.mavlink.link.MavlinkLink`, the
plot is the last `WINDOW_S` seconds up to now) and the replay (`LogSource`: a
`stviz.mavlink.logs.FlightLog` read with ``fields=True``, the plot is the `WINDOW_S` seconds up
to the time slider). It only reads; on a live link the parameter list is requested only when the
user presses the button (PARAM_REQUEST_LIST, a read).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import viser.uplot as uplot
from numpy.typing import NDArray

WINDOW_S = 30.0
NONE = "(none)"
RATE_ROWS = 40
PARAM_ROWS = 60
TABLE_EVERY = 5  # the type table and the parameters are redrawn every 5th update (it is long)


class LinkSource:
    """The live link's messages (of the selected system): t = s since the mirror started."""

    live = True

    def __init__(self, link: Any) -> None:
        self.link = link
        self.t0 = time.time()

    def rates(self) -> list[tuple[str, int, float | None]]:
        st = self.link.state()
        return [(k, n, st.message_rates_hz.get(k, 0.0)) for k, n in st.message_counts.items()]

    def fields(self, mtype: str) -> list[str]:
        return self.link.message_fields(mtype)

    def series(self, mtype: str, field: str, t_now: float | None) -> tuple[NDArray, NDArray]:
        t, v = self.link.message_series(mtype, field)
        now = time.time()
        keep = t >= now - WINDOW_S
        return t[keep] - self.t0, v[keep]

    def parameters(self) -> tuple[dict[str, float], int | None]:
        return self.link.parameters()

    def request_parameters(self) -> None:
        self.link.request_parameters()


class LogSource:
    """A log's messages: t = log time (s since its start)."""

    live = False

    def __init__(self, log: Any) -> None:
        self.log = log

    def rates(self) -> list[tuple[str, int, float | None]]:
        d = self.log.duration_s
        return [(k, n, n / d if d > 0 else None) for k, n in self.log.message_counts.items()]

    def fields(self, mtype: str) -> list[str]:
        s = self.log.series.get(mtype)
        return sorted(s.fields) if s is not None else []

    def series(self, mtype: str, field: str, t_now: float | None) -> tuple[NDArray, NDArray]:
        s = self.log.series.get(mtype)
        if s is None or field not in s.fields:
            return np.empty(0), np.empty(0)
        t1 = self.log.duration_s if t_now is None else t_now
        keep = (s.t >= t1 - WINDOW_S) & (s.t <= t1)
        return s.t[keep], s.fields[field][keep]

    def parameters(self) -> tuple[dict[str, float], int | None]:
        return dict(self.log.parameters), len(self.log.parameters)

    def request_parameters(self) -> None:  # a log's parameters are all there already
        pass


class InspectorPanel:
    """GUI folders "MAVLink inspector" and "Parameters"; call `update(t_now)` a few times a second."""

    def __init__(self, gui: Any, source: LinkSource | LogSource, notify: Callable[[str, str], None]) -> None:
        self.gui, self.source, self._notify = gui, source, notify
        self._types: tuple[str, ...] = ()
        self._params_shown: tuple[int, str] = (-1, "")
        self._calls = 0
        with gui.add_folder("MAVLink inspector", expand_by_default=False):
            self.rates_md = gui.add_markdown("_no messages yet_")
            self.type_dd = gui.add_dropdown("Message", [NONE], hint="message type to inspect")
            self.field_dd = gui.add_dropdown("Field", [NONE], hint="numeric field to plot")
            self.value_md = gui.add_markdown("_pick a message and a field_")
            z = np.zeros(2)
            where = "s since the mirror started" if source.live else "log time (s)"
            self.plot = gui.add_uplot(
                (z, z),
                (uplot.Series(label=where), uplot.Series(label="value", stroke="#1f77b4", width=1.5)),
                title=f"field over the last {WINDOW_S:g} s",
                aspect=2.0,
                scales={"x": uplot.Scale(time=False)},
            )
        with gui.add_folder("Parameters", expand_by_default=False):
            if source.live:
                gui.add_markdown("Read-only: the list is asked for only when you press the button.")
                gui.add_button("Request parameter list").on_click(self._on_request)
            self.param_filter = gui.add_text("Filter", "", hint="part of a parameter name")
            self.params_md = gui.add_markdown("")
        self.type_dd.on_update(self._on_type)

    def _on_request(self, event: Any) -> None:
        try:
            self.source.request_parameters()
        except Exception as err:
            self._notify("error", f"parameters: {err}")
            return
        self._notify("info", "parameter list requested (PARAM_REQUEST_LIST)")

    def _on_type(self, event: Any) -> None:
        fields = self.source.fields(str(self.type_dd.value))
        self.field_dd.options = fields or [NONE]
        self.field_dd.value = fields[0] if fields else NONE

    @property
    def selection(self) -> tuple[str, str] | None:
        mtype, f = str(self.type_dd.value), str(self.field_dd.value)
        return None if NONE in (mtype, f) else (mtype, f)

    def update(self, t_now: float | None = None) -> None:
        self._calls += 1
        if self._calls % TABLE_EVERY == 1 or TABLE_EVERY == 1:
            self._update_table()
        sel = self.selection
        if sel is not None:
            t, v = self.source.series(*sel, t_now)
            if len(t) >= 2:
                self.plot.data = (t, v)
            last = f"{v[-1]:.6g}" if len(v) else "–"
            when = "" if t_now is None else f" at t ≤ {t_now:.1f} s"
            _set(self.value_md, f"`{sel[0]}.{sel[1]}` = **{last}**{when} ({len(t)} samples in view)")

    def _update_table(self) -> None:
        rows = sorted(self.source.rates(), key=lambda r: (-(r[2] or 0.0), r[0]))
        types = tuple(sorted(r[0] for r in rows if not r[0].startswith("UNKNOWN_")))
        if types != self._types:
            self._types = types
            current = str(self.type_dd.value)
            self.type_dd.options = list(types) or [NONE]
            if current in types:
                self.type_dd.value = current
        lines = [f"| {k} | {n} | {'–' if hz is None else f'{hz:.1f}'} |" for k, n, hz in rows[:RATE_ROWS]]
        more = f"\n\n… and {len(rows) - RATE_ROWS} more types" if len(rows) > RATE_ROWS else ""
        _set(
            self.rates_md,
            f"**{len(rows)} message types**\n\n| message | count | Hz |\n|---|---:|---:|\n"
            + "\n".join(lines)
            + more,
        )
        self._update_params()

    def _update_params(self) -> None:
        values, count = self.source.parameters()
        key = (len(values), str(self.param_filter.value))
        if key == self._params_shown:
            return
        self._params_shown = key
        needle = key[1].strip().upper()
        names = [n for n in sorted(values) if needle in n.upper()]
        shown = "\n".join(f"| {n} | {_fmt(values[n])} |" for n in names[:PARAM_ROWS])
        more = f"\n\n… {len(names) - PARAM_ROWS} more: filter by name" if len(names) > PARAM_ROWS else ""
        total = "" if count is None else f" of {count}"
        self.params_md.content = (
            f"**{len(values)}{total} parameters**\n\n| name | value |\n|---|---:|\n{shown}{more}"
            if values
            else "_no parameters yet_"
        )


def _set(md: Any, text: str) -> None:
    """Send a markdown's content only when it changed."""
    if md.content != text:
        md.content = text


def _fmt(v: float) -> str:
    return f"{v:.0f}" if math.isfinite(v) and v == int(v) else f"{v:.6g}"
