"""Plug-in controllers: ``--controller-file FILE.py`` and the ``stviz.controllers`` entry points.

A file registers every ``stviz.control.Controller`` subclass it defines, under its ``name``;
an installed package registers what its entry points in the group ``stviz.controllers``
name (a Controller subclass, or a module whose subclasses all register). Code is loaded
only from the command line, the Python API and installed packages, never from a browser.

Each class is checked before it joins ``stviz.control.REGISTRY``: a name, a label, a
summary, ``horizontal`` written, ``tunables`` as gain -> (min, max, default, unit) with
min < max and the default inside. Every problem is one line naming the file.
"""

from __future__ import annotations

import hashlib
import importlib.util
import inspect
import math
import re
import sys
import traceback
from collections.abc import Iterable
from importlib import metadata
from pathlib import Path
from types import ModuleType
from typing import Any

from stviz.control import BUILTINS, REGISTRY, Controller
from stviz.errors import UserError

#: the entry-point group installed packages register controllers under
ENTRY_POINT_GROUP = "stviz.controllers"
#: a controller name: what --controller, presets and the dashboard take
NAME_RE = re.compile(r"^[a-z][a-z0-9_-]{0,39}$")
GAIN_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]{0,39}$")

#: files loaded in this process, resolved path -> names they registered (sweeps hand them to workers)
_FILES: dict[Path, tuple[str, ...]] = {}
#: where each plug-in controller came from (file or entry point), for error lines
_ORIGIN: dict[str, str] = {}
_entry_points_loaded = False


class PluginError(UserError, ValueError):
    """A controller file or entry point that cannot be used, as one line naming it."""


def load_file(path: str | Path) -> tuple[str, ...]:
    """Import ``path`` and register every Controller subclass it defines; returns their names.

    Loading the same file again reloads it (a notebook cell run twice) and replaces what it
    registered before.
    """
    source = str(path)
    p = Path(path)
    if not p.is_file():
        raise PluginError(f"--controller-file {source}: {'is a folder' if p.is_dir() else 'no such file'}")
    if p.suffix != ".py":
        raise PluginError(f"--controller-file {source}: expected a Python file (.py)")
    resolved = p.resolve()
    digest = hashlib.blake2b(str(resolved).encode(), digest_size=6).hexdigest()
    mod_name = f"stviz_user_{re.sub(r'[^0-9A-Za-z_]', '_', p.stem)}_{digest}"
    spec = importlib.util.spec_from_file_location(mod_name, resolved)
    if spec is None or spec.loader is None:
        raise PluginError(f"--controller-file {source}: cannot be imported")
    module = importlib.util.module_from_spec(spec)
    sys.modules[mod_name] = module  # dataclasses and pickling look classes up by module
    try:
        spec.loader.exec_module(module)
    except Exception as err:  # the user's code: any error is theirs, said in one line
        sys.modules.pop(mod_name, None)
        raise PluginError(f"--controller-file {source}: cannot load: {_where(err, resolved)}") from None
    classes = _defined_in(module)
    if not classes:
        raise PluginError(
            f"--controller-file {source}: defines no subclass of stviz.control.Controller "
            "(see README, Your own controller)"
        )
    for name in _FILES.pop(resolved, ()):
        REGISTRY.pop(name, None)
        _ORIGIN.pop(name, None)
    names = tuple(register(cls, f"--controller-file {source}") for cls in classes)
    _FILES[resolved] = names
    return names


def load_files(paths: Iterable[str | Path]) -> list[str]:
    """:func:`load_file` for each path (after the installed entry points); every name registered."""
    load_entry_points()
    out: list[str] = []
    for path in paths:
        out += load_file(path)
    return out


def loaded_files() -> tuple[str, ...]:
    """The files loaded in this process, as paths a worker process on this machine can load."""
    return tuple(str(p) for p in _FILES)


def ensure_files(paths: Iterable[str]) -> None:
    """In a worker process: load whichever of ``paths`` this process has not loaded yet."""
    for path in paths:
        if Path(path).resolve() not in _FILES:
            load_files([path])


def load_entry_points() -> list[str]:
    """Register the controllers installed packages name in ``stviz.controllers`` (once per process)."""
    global _entry_points_loaded
    if _entry_points_loaded:
        return []
    _entry_points_loaded = True
    names: list[str] = []
    for ep in metadata.entry_points(group=ENTRY_POINT_GROUP):
        label = f"entry point {ep.name} = {ep.value} ({ENTRY_POINT_GROUP})"
        try:
            obj = ep.load()
        except Exception as err:
            raise PluginError(f"{label}: cannot load: {type(err).__name__}: {err}") from None
        if isinstance(obj, ModuleType):
            classes = _defined_in(obj)
        elif inspect.isclass(obj) and issubclass(obj, Controller):
            classes = [obj]
        else:
            raise PluginError(f"{label}: is neither a Controller subclass nor a module")
        names += [register(cls, label) for cls in classes]
    return names


def _defined_in(module: ModuleType) -> list[type[Controller]]:
    return [
        obj
        for obj in vars(module).values()
        if inspect.isclass(obj)
        and issubclass(obj, Controller)
        and obj.__module__ == module.__name__
        and not inspect.isabstract(obj)
        and "name" in obj.__dict__
    ]


def register(cls: type[Controller], source: str = "register()") -> str:
    """Check ``cls`` against the interface and add it to ``stviz.control.REGISTRY``; returns its name."""
    where = f"{source}: {cls.__name__}"
    name = cls.__dict__.get("name")
    if not isinstance(name, str) or not NAME_RE.match(name):
        raise PluginError(
            f"{where}: name must be a short lower-case word (letters, digits, - or _), got {name!r}"
        )
    where = f"{source}: controller {name!r}"
    if name in BUILTINS or name == "all":
        raise PluginError(f"{where}: is a built-in name; choose another")
    for attr in ("label", "summary"):
        if not isinstance(getattr(cls, attr, None), str):
            raise PluginError(f"{where}: needs a {attr} (a string)")
    n_args = len(inspect.signature(cls.horizontal).parameters)
    if n_args not in (2, 3):
        raise PluginError(f"{where}: horizontal must take (self, obs) or (self, obs, thrust)")
    _check_tunables(cls.tunables, where)
    if name in REGISTRY and _ORIGIN.get(name) != source and REGISTRY[name] is not cls:
        raise PluginError(f"{where}: already registered by {_ORIGIN.get(name, 'another file')}")
    REGISTRY[name] = cls
    _ORIGIN[name] = source
    return name


def _check_tunables(tunables: Any, where: str) -> None:
    if not isinstance(tunables, dict):
        raise PluginError(f"{where}: tunables must be a dict of gain -> (min, max, default, unit)")
    for key, spec in tunables.items():
        label = f"{where}: tunables[{key!r}]"
        if not isinstance(key, str) or not GAIN_RE.match(key):
            raise PluginError(f"{label}: a gain name must be an identifier (letters, digits, _)")
        if not isinstance(spec, tuple | list) or len(spec) != 4:
            raise PluginError(f"{label}: expected (min, max, default, unit), got {spec!r}")
        lo, hi, default, unit = spec
        numbers = (lo, hi, default)
        if not all(
            isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) for v in numbers
        ):
            raise PluginError(f"{label}: min, max and default must be finite numbers, got {spec!r}")
        if not lo < hi:
            raise PluginError(f"{label}: min {lo:g} must be below max {hi:g}")
        if not lo <= default <= hi:
            raise PluginError(f"{label}: default {default:g} is outside [{lo:g}, {hi:g}]")
        if not isinstance(unit, str):
            raise PluginError(f"{label}: the unit must be a string, got {unit!r}")


def unload_all() -> None:
    """Forget every plug-in controller (a notebook starting over, a test cleaning up)."""
    for name in list(_ORIGIN):
        REGISTRY.pop(name, None)
    _ORIGIN.clear()
    _FILES.clear()


def origin(name: str) -> str | None:
    """Where the plug-in controller ``name`` came from (a file or an entry point), else None."""
    return _ORIGIN.get(name)


def _where(err: BaseException, path: Path) -> str:
    """``SyntaxError: invalid syntax (line 3)``: the exception and the line of ``path`` it came from."""
    text = " ".join(str(err).split()) or "(no message)"
    if isinstance(err, SyntaxError):
        return f"SyntaxError: {err.msg} (line {err.lineno})"
    lines = [f.lineno for f in traceback.extract_tb(err.__traceback__) if Path(f.filename) == path]
    at = f" (line {lines[-1]})" if lines else ""
    return f"{type(err).__name__}: {text}{at}"


def add_argument(parser: Any) -> None:
    """``--controller-file FILE.py`` (repeatable) on an argparse parser: run, serve, sweep, tune."""
    parser.add_argument(
        "--controller-file",
        dest="controller_files",
        action="append",
        default=[],
        metavar="FILE.py",
        help="register every stviz.control.Controller subclass FILE defines, under its name (repeatable)",
    )
