"""The dashboard's envelope panel: several controllers over a disturbance grid, and who wins each cell.

The computation is ``stviz.sweep.envelope.run_envelope`` (what ``stviz sweep`` does
with several controllers), run in a background thread on the current preset's
gains; the heat maps say whose gains they are.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import viser

from stviz.app.background import BackgroundJob, figure_pixels, two_ranges
from stviz.control import REGISTRY
from stviz.errors import UserError
from stviz.presets import Preset

#: disturbance keys the grid may vary (labels -> dotted preset keys)
KEYS = {
    "matched amplitude (N m)": "matched.amplitude",
    "matched frequency (rad/s)": "matched.frequency",
    "matched bias (N m)": "matched.bias",
    "wind speed L (m/s)": "wind.speed",
}


class EnvelopePanel:
    """Two disturbance ranges and the controllers in; per-controller heat maps and the winner map out."""

    def __init__(
        self,
        server: viser.ViserServer,
        preset: Callable[[], Preset],
        notify: Callable[[str, str], None],
    ) -> None:
        self.server, self._preset, self._notify = server, preset, notify
        self.result: Any = None
        self._job = BackgroundJob(self._envelope, "an envelope", notify)
        gui = server.gui
        self.folder = gui.add_folder("Disturbance envelope", expand_by_default=False)
        labels = list(KEYS)
        with self.folder:
            gui.add_markdown(
                "Where each controller wins: the ticked controllers fly the same grid of disturbances on the "
                "same wind seeds, **with the current gains** (tune them fairly first to compare fairly). "
                "× marks a cell where a controller diverged."
            )
            self.pick = {
                n: gui.add_checkbox(f"fly {n}", n in ("pd", "pid", "super-twisting")) for n in REGISTRY
            }
            self.k1 = gui.add_dropdown("Disturbance 1", labels, initial_value=labels[0])
            self.r1 = gui.add_vector3(
                "from, to, n  ", (0.0, 0.2, 9.0), step=0.01, hint="linspace(from, to, n)"
            )
            self.k2 = gui.add_dropdown("Disturbance 2", labels, initial_value=labels[1])
            self.r2 = gui.add_vector3(
                "from, to, n   ", (0.05, 1.0, 8.0), step=0.01, hint="linspace(from, to, n)"
            )
            self.seeds = gui.add_number(
                "Envelope seeds", 1, min=1, max=20, step=1, hint="wind seeds per cell"
            )
            self.from_s = gui.add_number("Envelope metrics from (s)", 20.0, min=0.0, max=1e4, step=1.0)
            self.button = gui.add_button("Run envelope", hint="stviz sweep with several controllers")
            self.button.on_click(lambda e: self._start())
            self.progress = gui.add_progress_bar(0.0, visible=False)
            self.summary_md = gui.add_markdown("")
            self.image = gui.add_image(
                np.full((4, 4, 3), 255, dtype=np.uint8), label="envelope", visible=False
            )

    def _grid(self) -> dict[str, np.ndarray]:
        picks = [(self.k1.value, self.r1.value), (self.k2.value, self.r2.value)]
        return two_ranges("envelope", "disturbances", picks, KEYS.__getitem__)

    def _start(self) -> None:
        self._job.start()

    def run_now(self) -> Any:
        """Run with the panel's settings in this thread (the button runs it in another)."""
        return self._job.run_now()

    def _envelope(self) -> Any:
        from stviz.sweep.envelope import run_envelope

        try:
            grid = self._grid()
            names = [n for n, h in self.pick.items() if h.value]
            self.button.disabled = True
            self.progress.visible = True
            self.progress.value = 0.0

            def progress(done: int, total: int) -> None:
                self.progress.value = 100.0 * done / max(total, 1)

            result = run_envelope(
                self._preset(), grid, names, seeds=int(self.seeds.value),
                metrics_from=float(self.from_s.value), progress=progress,
            )  # fmt: skip
        except UserError as err:
            self._notify("error", f"envelope: {err}")
            return None
        finally:
            self.button.disabled = False
            self.progress.visible = False
        self.show(result)
        return result

    def show(self, result: Any) -> None:
        self.result = result
        self.image.image = figure_pixels(result.heatmap, "envelope.png")
        self.image.visible = True
        s = result.summary()
        rows = ["| controller | wins | diverged cells | median RMSE m |", "|---|---|---|---|"]
        for c in result.controllers:
            p = s["per_controller"][c]
            med = "—" if p["median"] is None else f"{p['median']:.4g}"
            rows.append(f"| {c} | {s['wins'][c]} | {p['diverged_cells']} | {med} |")
        self.summary_md.content = f"{s['cells']} cells, gains of preset `{s['preset']}`\n\n" + "\n".join(rows)
