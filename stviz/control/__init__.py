"""Controllers: one interface (``Controller``), a registry keyed by name."""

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


def make_controller(name: str, gains: Gains, params: VehicleParams, period: float) -> Controller:
    """Instantiate the controller registered as ``name``."""
    try:
        cls = REGISTRY[name]
    except KeyError:
        raise ValueError(f"unknown controller {name!r}; expected one of {', '.join(REGISTRY)}") from None
    return cls(gains, params, period)


__all__ = ["REGISTRY", "Command", "Controller", "Gains", "Observation", "make_controller", "observe"]
