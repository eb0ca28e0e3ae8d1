"""Lessons: TOML files of ordered steps, each a preset (or changes to the last), the controllers
flown, a Markdown caption, optional timed events, and the claims the caption makes.

A lesson file::

    name = "pd-vs-super-twisting"          # optional; the file's stem otherwise
    title = "PD vs super-twisting"
    description = "one line for stviz lessons"

    [[steps]]
    title = "The paper's comparison"
    preset = "paper-sim"                   # a built-in preset or a path (relative to the lesson)
    controllers = ["pd", "super-twisting"]
    caption = '''Markdown shown to the class.'''

    [[steps]]                              # no preset: the previous step's, changed
    changes = { "matched.amplitude" = 0.1 }
    controllers = ["pd", "super-twisting"]
    caption = "..."
    events = [{ t = 15.0, key = "matched.amplitude", value = 0.2 }]   # as a preset's [[events]]

    [[steps.claims]]                       # what the caption says, checked by the tests
    lower = "super-twisting"               # this controller's metric ...
    than = "pd"                            # ... is below this one's (times factor)
    metric = "rmse"                        # rmse, max_abs, chattering, effort
    factor = 0.5
    from = 20.0                            # metrics window start (s)
    axes = ["x", "y"]

A claim may instead say ``verdict = "necessary fails"`` (with ``axes``): super-twisting's
gain-condition verdict on those axes (``stviz.conditions``), or ``diverges = "name"``.
Every problem is one line naming the file and the field (``steps[1].controllers``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

from stviz.control import REGISTRY
from stviz.presets import (
    Preset,
    PresetError,
    load_preset,
    parse_toml,
    preset_dirs,
    preset_from_dict,
    preset_table,
    with_fields,
)

STEP_KEYS = ("title", "preset", "changes", "controllers", "caption", "events", "claims", "speed")
CLAIM_KEYS = ("lower", "than", "metric", "factor", "from", "axes", "verdict", "diverges")
METRICS = ("rmse", "max_abs", "chattering", "effort", "iae")
VERDICTS = ("sufficient holds", "only necessary holds", "necessary fails")


class LessonError(PresetError):
    """A lesson file that cannot be used; the message names the file and the field."""


@dataclass(frozen=True)
class Claim:
    """One measured statement of a step's caption."""

    lower: str | None = None
    than: str | None = None
    metric: str = "rmse"
    factor: float = 1.0
    start: float = 0.0  #: metrics window start (s), ``from`` in the file
    axes: tuple[str, ...] = ("x", "y")
    verdict: str | None = None
    diverges: str | None = None

    def describe(self) -> str:
        if self.verdict is not None:
            return f"super-twisting's conditions: {self.verdict} on {', '.join(self.axes)}"
        if self.diverges is not None:
            return f"{self.diverges} diverges"
        f = "" if self.factor == 1.0 else f"{self.factor:g} × "
        return f"{self.lower} {self.metric} < {f}{self.than}'s on {', '.join(self.axes)} from t = {self.start:g} s"


@dataclass(frozen=True)
class Step:
    title: str
    preset: Preset  #: what the step flies from t = 0, its timed events included
    controllers: tuple[str, ...]
    caption: str
    claims: tuple[Claim, ...] = ()
    speed: float | None = None


@dataclass(frozen=True)
class Lesson:
    name: str
    title: str
    description: str
    steps: tuple[Step, ...]
    source: str


def lesson_dirs() -> list[Path]:
    return [d / "lessons" for d in preset_dirs() if (d / "lessons").is_dir()]


@cache
def builtin_lessons() -> dict[str, Path]:
    """Built-in lesson name -> file (``presets/lessons/*.toml``)."""
    found: dict[str, Path] = {}
    for d in lesson_dirs():
        for f in sorted(d.glob("*.toml")):
            found.setdefault(f.stem, f)
    return found


def _str(value: Any, where: str) -> str:
    if not isinstance(value, str):
        raise LessonError(f"{where}: expected a string, got {type(value).__name__}")
    return value


def _claim(entry: Any, where: str, controllers: tuple[str, ...]) -> Claim:
    if not isinstance(entry, dict):
        raise LessonError(f"{where}: expected a table")
    for k in entry:
        if k not in CLAIM_KEYS:
            raise LessonError(f"{where}.{k}: unknown key (expected one of: {', '.join(CLAIM_KEYS)})")
    axes = entry.get("axes", ["x", "y"])
    if not isinstance(axes, list) or not axes or any(a not in ("x", "y") for a in axes):
        raise LessonError(f'{where}.axes: expected a list of "x" and "y"')
    start = entry.get("from", 0.0)
    if isinstance(start, bool) or not isinstance(start, (int, float)) or start < 0:
        raise LessonError(f"{where}.from: expected a time ≥ 0 s")
    if "verdict" in entry:
        if entry["verdict"] not in VERDICTS:
            raise LessonError(f"{where}.verdict: expected one of: {', '.join(VERDICTS)}")
        return Claim(verdict=entry["verdict"], axes=tuple(axes), start=float(start))
    if "diverges" in entry:
        if entry["diverges"] not in controllers:
            raise LessonError(f"{where}.diverges: {entry['diverges']!r} is not flown in this step")
        return Claim(diverges=entry["diverges"], start=float(start))
    for k in ("lower", "than"):
        if entry.get(k) not in controllers:
            raise LessonError(
                f"{where}.{k}: expected one of this step's controllers ({', '.join(controllers)})"
            )
    metric = entry.get("metric", "rmse")
    if metric not in METRICS:
        raise LessonError(f"{where}.metric: expected one of: {', '.join(METRICS)}")
    factor = entry.get("factor", 1.0)
    if isinstance(factor, bool) or not isinstance(factor, (int, float)) or factor <= 0:
        raise LessonError(f"{where}.factor: expected a number > 0")
    return Claim(entry["lower"], entry["than"], metric, float(factor), float(start), tuple(axes))


def _step(entry: Any, where: str, previous: Preset | None, base_dir: Path, source: str) -> Step:
    if not isinstance(entry, dict):
        raise LessonError(f"{where}: expected a table ([[steps]] entry)")
    for k in entry:
        if k not in STEP_KEYS:
            raise LessonError(f"{where}.{k}: unknown key (expected one of: {', '.join(STEP_KEYS)})")
    if "preset" in entry:
        name = _str(entry["preset"], f"{where}.preset")
        local = base_dir / name
        try:
            preset = load_preset(str(local) if local.suffix == ".toml" and local.is_file() else name)
        except PresetError as err:
            raise LessonError(f"{where}.preset: {err}") from None
    elif previous is None:
        raise LessonError(f"{where}.preset: missing (the first step names a preset)")
    else:
        preset = dataclasses.replace(previous, events=())
    changes = entry.get("changes", {})
    if not isinstance(changes, dict):
        raise LessonError(f'{where}.changes: expected a table of dotted keys, e.g. {{ "wind.speed" = 4.0 }}')
    if changes:
        preset = with_fields(preset, changes, f"{where}.changes")
    events = entry.get("events", [])
    if events:
        table = preset_table(preset)
        table["events"] = events
        preset = preset_from_dict(table, where)  # the preset machinery validates them
    controllers = entry.get("controllers", [preset.controller])
    if not isinstance(controllers, list) or not controllers:
        raise LessonError(f"{where}.controllers: expected a list of controller names")
    for c in controllers:
        if c not in REGISTRY:
            raise LessonError(
                f"{where}.controllers: unknown controller {c!r} (expected: {', '.join(REGISTRY)})"
            )
    names = tuple(controllers)
    preset = dataclasses.replace(preset, controller=names[0])
    claims = entry.get("claims", [])
    if not isinstance(claims, list):
        raise LessonError(f"{where}.claims: expected an array of tables ([[steps.claims]])")
    speed = entry.get("speed")
    if speed is not None and (
        isinstance(speed, bool) or not isinstance(speed, (int, float)) or not 0.25 <= speed <= 20
    ):
        raise LessonError(f"{where}.speed: expected 0.25 to 20")
    return Step(
        title=_str(entry.get("title", f"step {where}"), f"{where}.title"),
        preset=preset,
        controllers=names,
        caption=_str(entry.get("caption", ""), f"{where}.caption"),
        claims=tuple(_claim(c, f"{where}.claims[{i}]", names) for i, c in enumerate(claims)),
        speed=float(speed) if speed is not None else None,
    )


def load_lesson(name_or_path: str) -> Lesson:
    """A built-in lesson by name, or a lesson file; errors are one line naming the file and field."""
    builtin = builtin_lessons()
    if name_or_path in builtin:
        path, source = builtin[name_or_path], f"presets/lessons/{builtin[name_or_path].name}"
    elif name_or_path.endswith(".toml") or "/" in name_or_path:
        path, source = Path(name_or_path), name_or_path
    else:
        raise LessonError(
            f"--lesson: unknown lesson {name_or_path!r}; built-in lessons are {', '.join(builtin)} "
            "(or give a path to a .toml file)"
        )
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise LessonError(f"{source}: cannot read: {err}") from None
    try:
        table = parse_toml(text, source)
    except PresetError as err:
        raise LessonError(str(err)) from None
    try:
        for k in table:
            if k not in ("name", "title", "description", "steps"):
                raise LessonError(f"{k}: unknown key (expected name, title, description, steps)")
        steps_in = table.get("steps")
        if not isinstance(steps_in, list) or not steps_in:
            raise LessonError("steps: expected at least one [[steps]] entry")
        steps: list[Step] = []
        for i, entry in enumerate(steps_in):
            steps.append(
                _step(entry, f"steps[{i}]", steps[-1].preset if steps else None, path.parent, source)
            )
        return Lesson(
            name=_str(table.get("name", path.stem), "name"),
            title=_str(table.get("title", path.stem), "title"),
            description=_str(table.get("description", ""), "description"),
            steps=tuple(steps),
            source=source,
        )
    except PresetError as err:
        if str(err).startswith(source):
            raise
        raise LessonError(f"{source}: {err}") from None


@dataclass(frozen=True)
class ClaimResult:
    claim: Claim
    holds: bool
    detail: str  #: the measured numbers


def check_step(step: Step) -> list[ClaimResult]:
    """Fly ``step`` headless (its controllers on one disturbance realisation, its events included)
    and measure each of its claims."""
    from stviz.conditions import preset_report
    from stviz.results import compute_metrics, run_many
    from stviz.sim import DIVERGED

    runs = {r.controller: r for r in run_many(step.preset, step.controllers, analysis=False)}
    out = []
    for claim in step.claims:
        if claim.verdict is not None:
            report = preset_report(step.preset, True, claim.start)
            got = {a: report[a].verdict() for a in claim.axes}
            out.append(ClaimResult(claim, all(v == claim.verdict for v in got.values()), str(got)))
            continue
        if claim.diverges is not None:
            sim = runs[claim.diverges].sim
            out.append(ClaimResult(claim, sim.status == DIVERGED, f"{sim.status} at t = {sim.t:.2f} s"))
            continue
        assert claim.lower is not None and claim.than is not None
        lo, hi = runs[claim.lower].sim, runs[claim.than].sim
        if lo.status == DIVERGED:
            out.append(ClaimResult(claim, False, f"{claim.lower} diverged at t = {lo.t:.2f} s"))
            continue
        m_lo, m_hi = compute_metrics(lo, claim.start), compute_metrics(hi, claim.start)
        pairs = {a: (getattr(m_lo[a], claim.metric), getattr(m_hi[a], claim.metric)) for a in claim.axes}
        holds = hi.status == DIVERGED or all(a < claim.factor * b for a, b in pairs.values())
        detail = "; ".join(f"{a}: {x:.4g} vs {y:.4g}" for a, (x, y) in pairs.items())
        out.append(
            ClaimResult(claim, holds, detail + (f" ({claim.than} diverged)" if hi.status == DIVERGED else ""))
        )
    return out


def describe_lessons() -> list[tuple[str, str, int]]:
    """(name, title — description, number of steps) of each built-in lesson."""
    out = []
    for name in builtin_lessons():
        lesson = load_lesson(name)
        out.append((name, f"{lesson.title}: {lesson.description}", len(lesson.steps)))
    return out


__all__ = [
    "Claim", "ClaimResult", "Lesson", "LessonError", "Step", "builtin_lessons", "check_step",
    "describe_lessons", "load_lesson",
]  # fmt: skip
