"""The lesson in the page (``stviz serve --lesson NAME``) and the teacher's keyboard shortcuts.

Every page shows the step's caption; the teacher has Back / Next (a folder the class does not
see, and whose clicks the classroom refuses). A step posts one ``LoadPreset`` intent: its
preset with its timed events, flying its controllers from t = 0.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import viser

from stviz.app.loop import LoadPreset, Pause, Play, Reset, SetSpeed, SimLoop
from stviz.lessons import Lesson, Step


class LessonPanel:
    """Caption for everyone, Back / Next for the teacher; ``go(i)`` flies step ``i``."""

    def __init__(
        self,
        server: viser.ViserServer,
        loop: SimLoop,
        lesson: Lesson,
        show: Callable[[Step], None],
    ) -> None:
        """``show(step)``: make the dashboard's controls show the step's settings."""
        self.server, self.loop, self.lesson, self._show = server, loop, lesson, show
        self.index = -1
        self._fired = 0
        gui = server.gui
        self.caption = gui.add_markdown("", order=-100.0)  # above everything: the class reads it
        with gui.add_folder("Lesson steps", order=-99.0):
            self.buttons = gui.add_button_group("Step", ("Back", "Next"))
            self.buttons.on_click(self._on_click)
            self.where = gui.add_markdown("")

    def _on_click(self, event: Any) -> None:
        if event.client is None:
            return
        self.go(self.index + (1 if event.target.value == "Next" else -1))

    def go(self, index: int) -> None:
        """Fly step ``index`` (clamped to the lesson) from t = 0 and show its caption."""
        index = min(max(index, 0), len(self.lesson.steps) - 1)
        step = self.lesson.steps[index]
        self.index = index
        self.loop.post(LoadPreset(step.preset, step.controllers, keep_events=True))
        if step.speed is not None:
            self.loop.post(SetSpeed(step.speed))
        n = len(self.lesson.steps)
        self._fired = 0
        self.caption.content = self._caption(0)
        self.where.content = f"step {index + 1} of {n}: {step.title}"
        self._show(step)

    def _caption(self, fired: int) -> str:
        """The step's caption; its timed events listed, the first ``fired`` of them marked as flown."""
        step, n = self.lesson.steps[self.index], len(self.lesson.steps)
        events = ""
        if step.preset.events:
            at = ", ".join(
                f"{e.key} → {e.value:g} at t = {e.t:g} s" + (" **(now in force)**" if i < fired else "")
                for i, e in enumerate(sorted(step.preset.events, key=lambda e: e.t))
            )
            events = f"\n\n_Timed events: {at}._"
        return (
            f"### {self.lesson.title}: step {self.index + 1} of {n}\n**{step.title}** · flying "
            f"{', '.join(step.controllers)}\n\n{step.caption.strip()}{events}"
        )

    def show_fired(self, sim: Any) -> None:
        """Mark in the caption the step's timed events ``sim`` (the first flight) has flown."""
        if self.index < 0 or sim.start.events != self.lesson.steps[self.index].preset.events:
            return  # not (yet) the step's flight
        fired = fired_events(sim)
        if fired != self._fired:
            self._fired = fired
            self.caption.content = self._caption(fired)


def fired_events(sim: Any) -> int:
    """How many of the timed events of ``sim`` (a ``stviz.sim.Simulation``) it has flown so far."""
    return sum(1 for e in sim.start.events if e.step(sim.period) < sim.k)


def add_shortcuts(server: viser.ViserServer, loop: SimLoop, lesson: LessonPanel | None) -> list[Any]:
    """The teacher's keys: space plays or pauses, R resets, the arrows step through the lesson.

    viser's command hotkeys (also in its command palette, Ctrl+K). The page's handler (Mantine's
    ``useHotkeys``) ignores keys typed in an input, text area or select, so typing a number or a
    name never plays, pauses or resets; it cancels the key's default, so space on a focused
    button does not also click it. In a classroom the class's triggers are dropped by the server
    and its pages get the commands disabled (``Classroom.lock``).
    """

    def toggle(event: Any) -> None:
        loop.post(Pause() if loop.playing else Play())

    def bind(label: str, key: Any, fn: Callable[[Any], None], description: str) -> Any:
        cmd = server.gui.add_command(label, description=description, hotkey=key)
        cmd.on_trigger(fn)
        return cmd

    cmds = [
        bind("Play / pause", "space", toggle, "space"),
        bind("Reset", "R", lambda e: loop.post(Reset()), "R"),
    ]
    if lesson is not None:
        cmds += [
            bind("Next step", "arrowright", lambda e: lesson.go(lesson.index + 1), "→"),
            bind("Previous step", "arrowleft", lambda e: lesson.go(lesson.index - 1), "←"),
        ]
    return cmds


__all__ = ["LessonPanel", "add_shortcuts", "fired_events"]
