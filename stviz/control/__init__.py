"""Controllers: one interface (``Controller``), a registry keyed by name.

The built-ins come first, in the compiled kernel's order (``BUILTINS``); plug-in
controllers (``stviz.plugins``: ``--controller-file``, the ``stviz.controllers``
entry points) join after them and fly on the Python reference engine.
"""

from __future__ import annotations

from stviz.control.base import Command, Controller, Observation, observe
from stviz.control.gains import Gains
from stviz.control.pd import PD
from stviz.control.pid import PID
from stviz.control.smc import SMCSign, SMCTanh
from stviz.control.super_twisting import SuperTwisting
from stviz.model import VehicleParams

#: every controller by its command-line name
REGISTRY: dict[str, type[Controller]] = {cls.name: cls for cls in (PD, SuperTwisting, SMCSign, SMCTanh, PID)}
#: the built-in controllers' names, the ones the compiled kernel flies
BUILTINS: tuple[str, ...] = tuple(REGISTRY)


def is_plugin(name: str) -> bool:
    """Whether ``name`` is a registered plug-in controller (flown on the Python reference engine)."""
    return name in REGISTRY and name not in BUILTINS


def make_controller(name: str, gains: Gains, params: VehicleParams, period: float) -> Controller:
    """Instantiate the controller registered as ``name``."""
    try:
        cls = REGISTRY[name]
    except KeyError:
        raise ValueError(f"unknown controller {name!r}; expected one of {', '.join(REGISTRY)}") from None
    return cls(gains, params, period)


__all__ = [
    "BUILTINS",
    "REGISTRY",
    "Command",
    "Controller",
    "Gains",
    "Observation",
    "is_plugin",
    "make_controller",
    "observe",
]
