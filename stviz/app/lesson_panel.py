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
        events = ""
        if step.preset.events:
            at = ", ".join(f"{e.key} → {e.value:g} at t = {e.t:g} s" for e in step.preset.events)
            events = f"\n\n_Timed events: {at}._"
        self.caption.content = (
            f"### {self.lesson.title}: step {index + 1} of {n}\n**{step.title}** · flying "
            f"{', '.join(step.controllers)}\n\n{step.caption.strip()}{events}"
        )
        self.where.content = f"step {index + 1} of {n}: {step.title}"
        self._show(step)


def add_shortcuts(server: viser.ViserServer, loop: SimLoop, lesson: LessonPanel | None) -> list[Any]:
    """The teacher's keys: space plays or pauses, R resets, the arrows step through the lesson."""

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


__all__ = ["LessonPanel", "add_shortcuts"]
