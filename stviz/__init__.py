"""stviz: a live laboratory for quadrotor trajectory tracking with super-twisting control.

The core (model, reference, disturbance, control, analysis, sim, presets) is
pure: it imports neither viser nor pymavlink. ``stviz.fly`` and
``stviz.compare`` are the Python API (``stviz.api``), imported on first use.
"""

from typing import Any

__version__ = "0.1.0"


def __getattr__(name: str) -> Any:
    if name in ("fly", "compare"):
        from stviz import api

        return getattr(api, name)
    raise AttributeError(f"module 'stviz' has no attribute {name!r}")
