"""The dashboard's "Tune fairly" panel: ``stviz tune`` in a background thread, its progress, load a result.

The tuning itself is ``stviz.sweep.tune.tune`` (the same as ``stviz tune``): every
ticked controller gets the same optimizer, budget, seeds, cost and limits.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import viser

from stviz.app.background import BackgroundJob
from stviz.control import REGISTRY
from stviz.errors import UserError
from stviz.presets import Preset


class TunePanel:
    """Controllers, budget and limits in; a table of before/after and a load button per controller out."""

    def __init__(
        self,
        server: viser.ViserServer,
        preset: Callable[[], Preset],
        load: Callable[[Preset], None],
        notify: Callable[[str, str], None],
    ) -> None:
        self.server, self._preset, self._load, self._notify = server, preset, load, notify
        self.report: Any = None
        self._job = BackgroundJob(self._tune, "tuning", notify)
        self._loaders: list[Any] = []
        gui = server.gui
        self.folder = gui.add_folder("Tune fairly", expand_by_default=False)
        with self.folder:
            gui.add_markdown(
                "Every ticked controller gets the **same** optimizer (differential evolution), budget of "
                "flights, wind seeds, cost (mean RMSE from the window's start) and limits. "
                "The preset's own gains are in the first generation: a result is never worse."
            )
            self.pick = {
                n: gui.add_checkbox(f"tune {n}", n in ("pid", "super-twisting"), hint=REGISTRY[n].summary)
                for n in REGISTRY
            }
            self.budget = gui.add_number("Budget (flights)", 120, min=20, max=100_000, step=10,
                                         hint="flights per controller, the same for each")  # fmt: skip
            self.seeds = gui.add_number(
                "Tune seeds", 1, min=1, max=20, step=1, hint="wind seeds per candidate"
            )
            self.search_seed = gui.add_number("Search seed", 0, min=0, max=2**31 - 1, step=1,
                                              hint="same seed, same gains")  # fmt: skip
            self.from_s = gui.add_number("Cost from (s)", 20.0, min=0.0, max=1e4, step=1.0)
            self.max_chatter = gui.add_number(
                "Max chatter (N m/s, 0 = none)", 0.0, min=0.0, max=1e4, step=0.01
            )
            self.max_tilt = gui.add_number("Max tilt (deg, 0 = none)", 0.0, min=0.0, max=85.0, step=1.0)
            self.button = gui.add_button("Tune", hint="stviz tune, in the dashboard")
            self.button.on_click(lambda e: self._start())
            self.progress = gui.add_progress_bar(0.0, visible=False)
            self.status_md = gui.add_markdown("")
            self.result_md = gui.add_markdown("")
            self.load_folder = gui.add_folder("Load a tuned controller", visible=False)

    def _start(self) -> None:
        self._job.start()

    def run_now(self) -> Any:
        """Run with the panel's settings in this thread (the button runs it in another)."""
        return self._job.run_now()

    def _tune(self) -> Any:
        from stviz.sweep.tune import Limits, tune

        names = [n for n, h in self.pick.items() if h.value]
        if not names:
            self._notify("error", "tune: tick at least one controller")
            return None
        limits = Limits(
            float(self.max_chatter.value) or None,
            float(self.max_tilt.value) or None,
        )
        self.button.disabled = True
        self.progress.visible = True
        self.progress.value = 0.0

        def progress(name: str, done: int, total: int) -> None:
            i = names.index(name)
            self.progress.value = 100.0 * (i + done / max(total, 1)) / len(names)
            self.status_md.content = f"tuning **{name}**: {done} of {total} flights"

        try:
            report = tune(
                self._preset(), names, int(self.budget.value), int(self.seeds.value), int(self.search_seed.value),
                "rmse", float(self.from_s.value), limits, progress=progress,
            )  # fmt: skip
        except UserError as err:
            self._notify("error", f"tune: {err}")
            self.status_md.content = ""
            return None
        finally:
            self.button.disabled = False
            self.progress.visible = False
        self.show(report)
        return report

    def show(self, report: Any) -> None:
        self.report = report
        lines = [
            f"budget {report.budget} flights each, {len(report.seeds)} seed(s), search seed {report.seed}",
            "",
            "| controller | RMSE before m | after m | chatter N m/s | tilt deg | limits | flights |",
            "|---|---|---|---|---|---|---|",
        ]
        for name, r in report.results.items():

            def f(e: Any) -> str:
                return "diverged" if e.diverged else f"{e.metric:.4f}" + ("" if e.feasible else " (outside)")

            lines.append(
                f"| {name} | {f(r.before)} | {f(r.after)} | {r.after.chattering:.3f} | {r.after.tilt_deg:.1f} | "
                f"{'met' if r.after.feasible else 'NOT met'} | {r.flights} |"
            )
        self.result_md.content = "\n".join(lines)
        self.status_md.content = "done"
        for h in self._loaders:
            h.remove()
        self._loaders = []
        gui = self.server.gui
        with self.load_folder:
            for name in report.results:
                h = gui.add_button(f"Load tuned {name}", hint="its gains into the running dashboard")
                h.on_click(lambda e, name=name: self.load(name))
                self._loaders.append(h)
            if len(report.results) > 1:
                h = gui.add_button(
                    "Load all tuned", hint="every tuned controller's gains at once: fly them in Compare mode"
                )
                h.on_click(lambda e: self.load_all())
                self._loaders.append(h)
        self.load_folder.visible = True

    def load_all(self) -> Preset | None:
        """The current preset with every tuned controller's gains, unless two tuned the same gain."""
        from stviz.sweep.tune import with_tuned_gains

        gains: dict[str, float] = {}
        for name, r in self.report.results.items():
            shared = sorted(set(gains) & set(r.gains))
            if shared:
                self._notify("error", f"tune: {name} and another controller both tuned {shared[0]}; load one")
                return None
            gains |= r.gains
        preset = with_tuned_gains(self._preset(), gains, "dashboard (tuned gains)")
        self._load(preset)
        self._notify("info", f"loaded the tuned gains of {', '.join(self.report.results)}")
        return preset

    def load(self, name: str) -> Preset:
        preset = self.report.results[name].preset
        self._load(preset)
        self._notify("info", f"loaded tuned {name} gains")
        return preset
