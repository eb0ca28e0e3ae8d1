"""The dashboard's sliding-mode diagnostics, live per flown controller (issue 11).

Phase portraits (s, s') per axis, the super-twisting integral w against the matched
perturbation -kappa tau_d it estimates, the reaching time against Moreno–Osorio's bound, and
chattering as amplitude, frequency, power and total variation of the torque and the rotor pair.
All numbers come from ``stviz.diagnostics`` and ``stviz.chattering`` on the flights' traces;
nothing here computes physics. The renderer calls :meth:`DiagnosticsPanel.render` at 1 Hz; it sends nothing while no flight moves.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import viser
import viser.uplot as uplot
from numpy.typing import NDArray

from stviz.app import scene as sc
from stviz.app.loop import PLOT_WINDOW_S, SimLoop
from stviz.chattering import trace_chattering
from stviz.conditions import preset_l2
from stviz.diagnostics import REACH_BAND, estimator, phase_portrait, reaching_bound, reaching_time

#: samples per chart (the window is decimated to at most this many)
MAX_POINTS = 400
_COLUMNS = (
    "t",
    "s_x",
    "s_y",
    "w_x",
    "w_y",
    "dist_x",
    "dist_y",
    "tau_x",
    "tau_y",
    "rotor1",
    "rotor2",
    "rotor3",
    "rotor4",
)


class _Columns:
    """A trace's columns copied out under the loop's lock (``trace[column]`` as the analysis takes it)."""

    def __init__(self, trace: Any) -> None:
        self._data = {c: trace[c].copy() for c in _COLUMNS}

    def __getitem__(self, column: str) -> NDArray[np.float64]:
        return self._data[column]


def _decimate(n: int) -> slice:
    return slice(None, None, max(1, -(-n // MAX_POINTS)))


class DiagnosticsPanel:
    """A folder "Sliding-mode diagnostics": a switch (off by default), a flown-controller choice,
    two phase portraits, two estimator plots and a table; drawn from ``loop``'s flights."""

    def __init__(self, server: viser.ViserServer, loop: SimLoop) -> None:
        self.server, self.loop = server, loop
        gui = server.gui
        #: (epoch, controller, preset) -> the reaching bound per axis, computed once per run
        self._bounds: dict[tuple[int, str, int], dict[str, float | None]] = {}
        with gui.add_folder("Sliding-mode diagnostics"):
            # off by default: four live charts cost every viewer's page, on 2 slow cores too
            self.show = gui.add_checkbox(
                "Show diagnostics",
                False,
                hint="phase portraits, the integral as estimator, reaching, chattering",
            )
            self.pick = gui.add_dropdown(
                "Diagnose",
                (loop.primary,),
                initial_value=loop.primary,
                hint="which flown controller the plots show",
            )
            self.table_md = gui.add_markdown("")
            self._folder = gui.add_folder("Phase portrait and estimator")
        self.plots: dict[str, Any] = {}
        self._shown: str | None = None
        #: (epoch, controller, last sample time, metrics window) drawn last: a paused run is not re-sent
        self._drawn: tuple[Any, ...] | None = None

    def _build_plots(self, name: str) -> None:
        for h in self.plots.values():
            h.remove()
        gui = self.server.gui
        color = sc.hex_color(sc.COLORS.get(name, (31, 119, 180)))
        empty = (np.zeros(2), np.zeros(2))
        dots = uplot.Series(label="ṡ (m/s⁴)", stroke=color, width=0,
                            points={"show": True, "size": 3, "space": 0, "fill": color, "stroke": color})  # fmt: skip
        scales = {"x": uplot.Scale(time=False)}
        with self._folder:
            for axis in ("x", "y"):
                self.plots[f"phase_{axis}"] = gui.add_uplot(
                    empty, (uplot.Series(label=f"s_{axis} (m/s³)"), dots),
                    title=f"phase portrait (s_{axis}, ṡ_{axis}), {name}, last {PLOT_WINDOW_S:g} s", aspect=1.4, scales=scales,
                )  # fmt: skip
            for axis in ("x", "y"):
                series = (
                    uplot.Series(label="t (s)"),
                    uplot.Series(label=f"w_{axis}", stroke=color, width=1.5),
                    uplot.Series(
                        label="−κ τ_d", stroke="#222222", width=1.5, dash=[6, 4]
                    ),  # on top: both show
                )
                self.plots[f"est_{axis}"] = gui.add_uplot(
                    (np.zeros(2),) * 3, series, title=f"integral w_{axis} vs matched perturbation (m/s⁴), {name}",
                    aspect=2.0, scales=scales, visible=name == "super-twisting",
                )  # fmt: skip
        self._shown = name

    def render(self) -> None:
        """Copy the flights' traces under the loop's lock, then redraw (outside it)."""
        if not self.show.value:
            if self.plots or self.table_md.content:
                for h in self.plots.values():
                    h.remove()
                self.plots, self._shown, self._drawn = {}, None, None
                self.table_md.content = ""
            return
        loop = self.loop
        with loop._lock:
            flights = [(f.name, f.sim.start, f.sim.period, _Columns(f.sim.trace)) for f in loop.flights]
            epoch, start = loop.epoch, loop.metrics_from
        names = tuple(n for n, *_ in flights)
        if not names:
            return
        if tuple(self.pick.options) != names:
            self.pick.options = names
        if self.pick.value not in names:
            self.pick.value = names[0]
        chosen = self.pick.value
        state = (epoch, chosen, start, tuple((n, tr["t"].size) for n, _, _, tr in flights))
        if state == self._drawn:
            return  # nothing flew since the last frame (paused, finished): send nothing
        self._drawn = state
        if chosen != self._shown:
            self._build_plots(chosen)
        lines = [
            f"Reaching: first |s| ≤ {REACH_BAND:g} m/s³ from t = 0; bound: Moreno–Osorio's Lyapunov estimate "
            "(super-twisting, ℓ₂ from the preset). Chattering from t = "
            f"{start:g} s: the part of the signal above 2 Hz (amplitude, frequency, power) and total variation.",
            "",
            "| controller | axis | reached s | bound s | torque amp N m | Hz | power N²m² | TV N m/s | rotors amp N |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for name, preset, period, tr in flights:
            t = tr["t"]
            if t.size < 3:
                continue
            bounds = self._bound(epoch, name, preset, tr)
            chat = trace_chattering(tr, start) if t[-1] > start + 1.0 else None
            for axis in ("x", "y"):
                reach = reaching_time(t, tr[f"s_{axis}"])
                bound = bounds.get(axis)
                row = [name, axis, _num(reach), _num(bound) if name == "super-twisting" else "—"]
                if chat is not None:
                    c, r = chat[axis]["torque"], chat[axis]["rotors"]
                    row += [
                        _num(c.amplitude),
                        _num(c.frequency_hz),
                        _num(c.power),
                        _num(c.total_variation),
                        _num(r.amplitude),
                    ]
                else:
                    row += ["…"] * 5
                lines.append("| " + " | ".join(row) + " |")
            if name == chosen:
                self._draw(tr, preset, period)
        self.table_md.content = "\n".join(lines)

    def _bound(self, epoch: int, name: str, preset: Any, tr: _Columns) -> dict[str, float | None]:
        key = (epoch, name, id(preset))
        if key not in self._bounds:
            out: dict[str, float | None] = {}
            if name == "super-twisting":
                t = tr["t"]
                period = float(t[1] - t[0])
                for axis in ("x", "y"):
                    st = getattr(preset.super_twisting, axis)
                    s = tr[f"s_{axis}"]
                    x2_0 = (s[1] - s[0]) / period + st.g1 * math.sqrt(abs(s[0])) * math.copysign(1.0, s[0])
                    out[axis] = reaching_bound(
                        st.g1, st.g2, preset_l2(preset, axis), float(s[0]), float(x2_0)
                    )
            self._bounds = {k: v for k, v in self._bounds.items() if k[0] == epoch}  # earlier runs' go
            self._bounds[key] = out
        return self._bounds[key]

    def _draw(self, tr: _Columns, preset: Any, period: float) -> None:
        t = tr["t"]
        window = t >= t[-1] - PLOT_WINDOW_S
        for axis in ("x", "y"):
            s, ds = phase_portrait(tr[f"s_{axis}"][window], period)
            order = np.argsort(s, kind="stable")[_decimate(s.size)]  # uPlot wants its x sorted
            if s.size >= 2:
                self.plots[f"phase_{axis}"].data = (s[order], ds[order])
            w, target = estimator(tr, preset, axis)
            pick = _decimate(int(np.count_nonzero(window)))
            self.plots[f"est_{axis}"].data = (t[window][pick], w[window][pick], target[window][pick])


def _num(v: float | None) -> str:
    if v is None or not math.isfinite(v):
        return "—"
    return f"{v:.3g}"
