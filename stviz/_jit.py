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
    dirs = [here / "__pycache__"]
    custom = os.environ.get("NUMBA_CACHE_DIR")
    if custom:
        dirs.append(Path(custom))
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
