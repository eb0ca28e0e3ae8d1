"""Optional JIT compilation of the hot numeric functions.

The physics and control laws are written as plain scalar float code so that the
same source runs interpreted (``STVIZ_JIT=0`` or numba missing) and compiled by
numba. One source, two speeds: the interpreted path is the readable reference,
the compiled one is what users run.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any, TypeVar

F = TypeVar("F", bound=Callable[..., Any])

_ENABLED = os.environ.get("STVIZ_JIT", "1") not in ("0", "false", "no")

try:  # numba is a declared dependency, but the core must still work without it
    if not _ENABLED:
        raise ImportError
    import numba as _numba
except ImportError:  # pragma: no cover - exercised with STVIZ_JIT=0
    _numba = None


JIT_ACTIVE = _numba is not None


def njit(func: F) -> F:
    """Compile ``func`` with numba (cached, no Python fallback) when available.

    No C-callable (``cfunc``) wrapper: these functions are called from Python and
    from compiled code, never through a C function pointer, and building the
    wrapper is compile time every first run pays.
    """
    if _numba is None:
        return func
    return _numba.njit(cache=True, fastmath=False, nogil=True, no_cfunc_wrapper=True)(func)  # type: ignore[no-any-return]


def kernel_deps_digest() -> str:
    """Digest of the sources the compiled kernel inlines besides its own file."""
    import hashlib
    from pathlib import Path

    here = Path(__file__).resolve().parent
    deps = [
        here / "model.py",
        here / "control" / "laws.py",
        here / "reference.py",
        here / "analysis.py",
        here / "sensors.py",
    ]
    return hashlib.sha256(b"".join(d.read_bytes() for d in deps if d.is_file())).hexdigest()


def kernel_cache_is_cold() -> bool:
    """True when numba has no usable cached build of the kernel (first run, or the physics changed)."""
    if _numba is None:
        return False
    import glob
    from pathlib import Path

    here = Path(__file__).resolve().parent
    stamp = here / "__pycache__" / "kernel.deps-sha256"
    try:
        if stamp.is_file() and stamp.read_text() != kernel_deps_digest():
            return True
    except OSError:
        pass
    custom = os.environ.get("NUMBA_CACHE_DIR")  # numba then caches there and only there
    dirs = [Path(custom)] if custom else [here / "__pycache__"]
    return not any(glob.glob(str(d / "**" / "kernel._fly-*.nbi"), recursive=True) for d in dirs)


def announce_compile() -> None:
    """Say on screen that the first run compiles (a few seconds), before it happens."""
    if kernel_cache_is_cold():
        import sys

        print(
            "stviz: compiling the simulation kernel (first run after install, a few seconds; cached after)...",
            file=sys.stderr,
            flush=True,
        )


# --- flying interpreted while the kernel compiles elsewhere --------------------------
# A numba dispatcher runs its Python body when it is swapped out of the module namespace
# that its callers look it up in: every compiled function here calls the others through
# module globals. ``run_interpreted`` swaps every dispatcher bound in a stviz module for its
# Python function, so nothing compiles in this process; ``run_compiled`` puts them back.
# The dashboard flies that way while a second process fills numba's cache
# (``stviz.app.warmup``), then loads the cached machine code (``load_signatures``) and swaps.
_SWAPPED: dict[int, Any] = {}  #: id(python function) -> its dispatcher, while interpreted
_INTERPRETED = False


def _stviz_modules() -> list[Any]:
    import sys

    return [
        m for n, m in list(sys.modules.items()) if m is not None and (n == "stviz" or n.startswith("stviz."))
    ]


def _is_dispatcher(value: Any) -> bool:
    if _numba is None:
        return False
    from numba.core.dispatcher import Dispatcher

    return isinstance(value, Dispatcher)


def interpreted_active() -> bool:
    """Whether the compiled functions currently run their Python bodies (``run_interpreted``)."""
    return _INTERPRETED


def run_interpreted() -> int:
    """Swap every compiled function bound in stviz's modules for its Python body; returns how many.

    Modules imported afterwards bind the Python bodies too (their ``from … import`` reads the
    swapped names), and ``run_compiled`` restores those as well. Nothing compiles meanwhile.
    """
    global _INTERPRETED
    if _numba is None:
        return 0
    n = 0
    for module in _stviz_modules():
        for name, value in list(vars(module).items()):
            if _is_dispatcher(value):
                _SWAPPED[id(value.py_func)] = value
                setattr(module, name, value.py_func)
                n += 1
    _INTERPRETED = n > 0
    return n


def run_compiled() -> int:
    """Put the compiled functions back wherever ``run_interpreted`` left a Python body; returns how many."""
    global _INTERPRETED
    n = 0
    for module in _stviz_modules():
        for name, value in list(vars(module).items()):
            disp = _SWAPPED.get(id(value))
            if disp is not None and disp.py_func is value:
                setattr(module, name, disp)
                n += 1
    _INTERPRETED = False
    return n


def _dispatchers() -> dict[str, Any]:
    """Every compiled function of stviz's modules (swapped out or not), by module.qualname."""
    found: dict[str, Any] = {}
    for disp in [
        *_SWAPPED.values(),
        *(v for m in _stviz_modules() for v in vars(m).values() if _is_dispatcher(v)),
    ]:
        found[f"{disp.py_func.__module__}.{disp.py_func.__qualname__}"] = disp
    return found


def signatures_path() -> Any:
    """Where the dashboard keeps the signatures its warm-up compiled, beside numba's cache."""
    from pathlib import Path

    custom = os.environ.get("NUMBA_CACHE_DIR")
    return (
        Path(custom) if custom else Path(__file__).resolve().parent / "__pycache__"
    ) / "dashboard.signatures"


#: the key under which the signatures file lists the kernel's compiled pieces (``stviz.kernel.pieces``)
PIECES_KEY = "stviz.kernel:pieces"


def save_signatures(path: Any, merge: bool = False) -> int:
    """Write the signatures this process compiled (numba's types, pickled) to ``path``; returns how many.

    ``merge``: keep those the file already lists too (another process may have compiled more).
    """
    import pickle
    import sys
    from pathlib import Path

    sigs: dict[str, list[Any]] = {
        key: list(d.signatures) for key, d in _dispatchers().items() if d.signatures
    }
    kernel = sys.modules.get("stviz.kernel")
    if kernel is not None and kernel.built_pieces():
        sigs[PIECES_KEY] = kernel.built_pieces()
    path = Path(path)
    if merge and path.is_file():
        try:
            with open(path, "rb") as f:
                old = pickle.load(f)
        except Exception:  # unreadable: replaced by this process's
            old = {}
        for key, more in old.items() if isinstance(old, dict) else ():
            sigs.setdefault(key, [])
            sigs[key] += [sig for sig in more if sig not in sigs[key]]
    part = path.with_name(f"{path.name}.{os.getpid()}.part")
    with open(part, "wb") as f:
        pickle.dump(sigs, f)
    os.replace(part, path)  # whole or not at all, for a dashboard starting meanwhile
    return sum(len(v) for v in sigs.values())


def load_signatures(path: Any) -> tuple[int, list[str]]:
    """Give this process's dispatchers the signatures in ``path`` (from numba's cache, when there).

    Returns how many were loaded and the names of those that failed (a cache miss while
    interpreted cannot compile: the callees are Python functions then).
    """
    import pickle

    with open(path, "rb") as f:
        sigs = pickle.load(f)  # our own file, written by save_signatures
    mine = _dispatchers()
    loaded, failed = 0, []
    for key, sig_list in sigs.items():
        if key == PIECES_KEY:  # the kernel's pieces (C functions), after the dispatchers they call
            continue
        disp = mine.get(key)
        if disp is None:
            continue
        for sig in sig_list:
            if sig in disp.signatures:
                continue
            try:
                disp.compile(sig)
                loaded += 1
            except Exception:  # any numba error: that function compiles on first use instead
                failed.append(key)
    if sigs.get(PIECES_KEY):
        from stviz import kernel

        try:
            loaded += kernel.prepare([tuple(k) for k in sigs[PIECES_KEY]])
        except Exception:  # as above: compiled on first use instead
            failed.append(PIECES_KEY)
    return loaded, failed
