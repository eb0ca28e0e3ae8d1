"""The dashboard's sweep panel: a gain grid flown by the batch kernel, its heat map, click to load.

The sweep itself is ``stviz.sweep.run_sweep`` (the same as ``stviz sweep``),
run in a background thread; a cell's button loads that cell's gains into the
running dashboard as a preset.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import viser

from stviz.app.background import BackgroundJob, figure_pixels, two_ranges
from stviz.errors import UserError
from stviz.presets import Preset

KEYS = ("g1", "g2", "k1", "k2", "k3", "L")


class SweepPanel:
    """Two gain ranges and a seed count in, a heat map and a grid of clickable cells out."""

    def __init__(
        self,
        server: viser.ViserServer,
        preset: Callable[[], Preset],
        controller: Callable[[], str],
        load: Callable[[Preset], None],
        notify: Callable[[str, str], None],
    ) -> None:
        self.server, self._preset, self._controller, self._load, self._notify = (
            server,
            preset,
            controller,
            load,
            notify,
        )
        self.result: Any = None
        self._job = BackgroundJob(self._sweep, "a sweep", notify)
        self._cells: list[Any] = []
        gui = server.gui
        self.folder = gui.add_folder("Sweep", expand_by_default=False)
        with self.folder:
            gui.add_markdown("Fly a grid of gains (both axes) under several wind seeds in the batch kernel.")
            self.k1 = gui.add_dropdown(
                "Gain 1", KEYS, initial_value="g1", hint="super-twisting gain on x and y"
            )
            self.r1 = gui.add_vector3("from, to, n", (5.0, 25.0, 5.0), step=0.5, hint="linspace(from, to, n)")
            self.k2 = gui.add_dropdown(
                "Gain 2", KEYS, initial_value="g2", hint="super-twisting gain on x and y"
            )
            self.r2 = gui.add_vector3(
                "from, to, n ", (5.0, 25.0, 5.0), step=0.5, hint="linspace(from, to, n)"
            )
            self.seeds = gui.add_number(
                "Wind seeds", 2, min=1, max=50, step=1, hint="each cell under K seeds"
            )
            self.from_s = gui.add_number("Metrics from (s) ", 20.0, min=0.0, max=1e4, step=1.0)
            self.button = gui.add_button("Run sweep", hint="stviz sweep, in the dashboard")
            self.button.on_click(lambda e: self._start())
            self.progress = gui.add_progress_bar(0.0, visible=False)
            self.summary_md = gui.add_markdown("")
            self.image = gui.add_image(
                np.full((4, 4, 3), 255, dtype=np.uint8), label="heat map", visible=False
            )
            self.cells_folder = gui.add_folder("Cells: click to load those gains", visible=False)

    # --- running ------------------------------------------------------------------
    def _grid(self) -> dict[str, np.ndarray]:
        return two_ranges("sweep", "gains", [(self.k1.value, self.r1.value), (self.k2.value, self.r2.value)])

    def _start(self) -> None:
        self._job.start()

    def run_now(self) -> Any:
        """Run with the panel's settings in this thread (the button runs it in another)."""
        return self._job.run_now()

    def _sweep(self) -> Any:
        from stviz.sweep import run_sweep

        try:
            grid = self._grid()
        except UserError as err:
            self._notify("error", str(err))
            return None
        self.button.disabled = True
        self.progress.visible = True
        self.progress.value = 0.0

        def progress(done: int, total: int) -> None:
            self.progress.value = 100.0 * done / max(total, 1)

        try:
            result = run_sweep(
                self._preset(), grid, seeds=int(self.seeds.value), controller=self._controller(),
                metrics_from=float(self.from_s.value), progress=progress,
            )  # fmt: skip
        except UserError as err:
            self._notify("error", f"sweep: {err}")
            return None
        finally:
            self.button.disabled = False
            self.progress.visible = False
        self.show(result)
        return result

    # --- showing ------------------------------------------------------------------
    def show(self, result: Any) -> None:
        self.result = result
        self.image.image = figure_pixels(result.heatmap, "heatmap.png")
        self.image.visible = True
        best = result.best
        self.summary_md.content = (
            f"**best cell** {', '.join(f'{k} = {v:g}' for k, v in best.values.items())}: "
            f"{result.metric} mean {best.mean:.4g}, worst {best.worst:.4g}  \n`{best.command}`"
            if best is not None
            else "every cell diverged"
        )
        self._build_cells(result)

    def _build_cells(self, result: Any) -> None:
        for h in self._cells:
            h.remove()
        self._cells = []
        names = list(result.grid)
        mean = np.asarray(result.mean).reshape(result.shape)
        gui = self.server.gui
        with self.cells_folder:
            if len(names) == 1:
                rows = [(f"{names[0]}", list(range(result.cells)))]
            else:
                n1, n2 = result.shape
                rows = [(f"{names[1]} = {result.grid[names[1]][j]:g}", [i * n2 + j for i in range(n1)])
                        for j in reversed(range(n2))]  # fmt: skip
            for label, idx in rows:
                options = [f"{mean.flat[i]:.3g} [{i}]" for i in idx]  # [cell] keeps labels unique
                h = gui.add_button_group(
                    label,
                    options,
                    hint=f"columns: {names[0]} = {', '.join(f'{v:g}' for v in result.grid[names[0]])}",
                )
                h.on_click(lambda e: self.load_cell(int(str(e.target.value).rsplit("[", 1)[1].rstrip("]"))))
                self._cells.append(h)
        self.cells_folder.visible = True

    def load_cell(self, i: int) -> Preset:
        preset = self.result.preset_of(i)
        self._load(preset)
        self._notify("info", f"loaded sweep cell {i}: {self.result.command(i)}")
        return preset
