"""Controller gains as dataclasses, one per table of a preset."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from stviz.fields import param


def levant_gains(disturbance_bound: float) -> tuple[float, float]:
    """The paper's rule for super-twisting gains from the disturbance bound L: (1.5 sqrt L, 1.1 L)."""
    return 1.5 * math.sqrt(disturbance_bound), 1.1 * disturbance_bound


@dataclass(frozen=True)
class SuperTwistingAxis:
    """Super-twisting gains of one horizontal axis (Tables 1-4).

    k1..k3 place the poles of the motion on s = 0 (p^3 + k3 p^2 + k2 p + k1);
    g1, g2 are the super-twisting gains of eq 34. Give ``L`` instead of g1, g2
    to derive them by g1 = 1.5 sqrt L, g2 = 1.1 L.
    """

    k1: float = param(0.9, "1/s^3", "surface gain on position error", ge=-1e4, le=1e4)
    k2: float = param(1.5, "1/s^2", "surface gain on velocity error", ge=-1e4, le=1e4)
    k3: float = param(1.5, "1/s", "surface gain on acceleration error", ge=-1e4, le=1e4)
    g1: float = param(15.37, "m^0.5/s^2.5", "super-twisting gain on |s|^(1/2) sign(s)", ge=0.0, le=1e5)
    g2: float = param(12.75, "m/s^5", "super-twisting gain on the integral of sign(s)", ge=0.0, le=1e6)
    L: float | None = param(None, "m/s^5", "disturbance bound: derive g1, g2 from it", ge=0.0, le=1e6)
    k0: float = param(
        0.0, "1/s^4", "integral surface gain on the integral of the position error (0: the paper's surface)",
        ge=0.0, le=1e4,
    )  # fmt: skip

    def __post_init__(self) -> None:
        # with L given, g1 and g2 always follow it: one source of truth
        if self.L is not None:
            g1, g2 = levant_gains(self.L)
            object.__setattr__(self, "g1", g1)
            object.__setattr__(self, "g2", g2)

    def ignored_fields(self) -> set[str]:
        """Fields derived from others (not written back to TOML)."""
        return {"g1", "g2"} if self.L is not None else set()


@dataclass(frozen=True)
class SMCAxis:
    """First-order sliding mode on the same surface as super-twisting."""

    gain: float = param(80.0, "m/s^4", "switching gain K", ge=0.0, le=1e5)
    eps: float = param(0.5, "m/s^3", "boundary layer of tanh(s/eps) (smc-tanh only)", gt=0.0, le=1e4)


@dataclass(frozen=True)
class PDAxis:
    """Outer position PD of the cascade baseline, one axis."""

    kp: float = param(0.9, "1/s^2", "position gain", ge=0.0, le=1e4)
    kd: float = param(1.6, "1/s", "velocity gain", ge=0.0, le=1e4)


@dataclass(frozen=True)
class PDAttitude:
    """Inner attitude PD of the cascade baseline (scaled by the inertia)."""

    kp: float = param(100.0, "1/s^2", "attitude gain (omega_n^2)", ge=0.0, le=1e6)
    kd: float = param(20.0, "1/s", "attitude rate gain (2 zeta omega_n)", ge=0.0, le=1e4)
    max_tilt_deg: float = param(35.0, "deg", "tilt command limit", gt=0.0, le=80.0)


@dataclass(frozen=True)
class PDGains:
    """The cascade PD baseline. The paper publishes neither its PD's structure nor its gains."""

    x: PDAxis = field(default_factory=PDAxis)
    y: PDAxis = field(default_factory=PDAxis)
    attitude: PDAttitude = field(default_factory=PDAttitude)


@dataclass(frozen=True)
class PIDAxis:
    """Outer position PID of the PID cascade, one axis (position error e1 in m)."""

    kp: float = param(0.9, "1/s^2", "position gain", ge=0.0, le=1e4)
    ki: float = param(0.3, "1/s^3", "position integral gain", ge=0.0, le=1e4)
    kd: float = param(1.6, "1/s", "velocity gain (on the measured velocity)", ge=0.0, le=1e4)


@dataclass(frozen=True)
class PIDAttitude:
    """Inner attitude PID of the PID cascade (scaled by the inertia), as PX4 and ArduPilot fly."""

    kp: float = param(100.0, "1/s^2", "attitude gain", ge=0.0, le=1e6)
    ki: float = param(500.0, "1/s^3", "attitude integral gain", ge=0.0, le=1e7)
    kd: float = param(20.0, "1/s", "attitude rate gain (on the measured rate)", ge=0.0, le=1e4)
    max_tilt_deg: float = param(35.0, "deg", "tilt command limit", gt=0.0, le=80.0)


@dataclass(frozen=True)
class PIDGains:
    """The PID cascade baseline: integral action on both loops, anti-windup at the tilt and rotor limits."""

    x: PIDAxis = field(default_factory=PIDAxis)
    y: PIDAxis = field(default_factory=PIDAxis)
    attitude: PIDAttitude = field(default_factory=PIDAttitude)


@dataclass(frozen=True)
class AltitudeGains:
    """Altitude PD of eq 12."""

    kp: float = param(4.0, "1/s^2", "k_Pz", ge=0.0, le=1e4)
    kd: float = param(4.0, "1/s", "k_Dz", ge=0.0, le=1e4)


@dataclass(frozen=True)
class YawGains:
    """Yaw PD of eq 14 (torques, not scaled by inertia, as the paper writes it)."""

    a1: float = param(0.12, "N m s/rad", "a_psi1, on yaw rate", ge=0.0, le=1e3)
    a2: float = param(0.2, "N m/rad", "a_psi2, on yaw error", ge=0.0, le=1e3)


@dataclass(frozen=True)
class SuperTwisting:
    """Super-twisting gains for x (Table 1) and y (Table 2), and the law's options (both axes)."""

    x: SuperTwistingAxis = field(default_factory=SuperTwistingAxis)
    y: SuperTwistingAxis = field(
        default_factory=lambda: SuperTwistingAxis(k1=0.7, k2=1.5, k3=1.6, g1=15.37, g2=12.45)
    )
    discretization: str = param(
        "explicit", "", "eq 34 sampled explicitly (the paper) or implicitly (no discretisation chattering)",
        choices=("explicit", "implicit"),
    )  # fmt: skip
    saturated: bool = param(
        False, "", "hold the torque within the rotors' authority, the integral frozen while it saturates"
    )


@dataclass(frozen=True)
class SMC:
    """First-order sliding-mode gains for x and y."""

    x: SMCAxis = field(default_factory=SMCAxis)
    y: SMCAxis = field(default_factory=SMCAxis)


@dataclass(frozen=True)
class UserGains:
    """Gains of plug-in controllers, the ``[controllers.NAME]`` tables: only the values a preset
    or a live change gave (each controller's ``tunables`` default the rest).

    ``values``: ((controller name, ((gain, value), ...)), ...), sorted, so equal tables compare equal.
    """

    values: tuple[tuple[str, tuple[tuple[str, float], ...]], ...] = ()

    def of(self, name: str) -> dict[str, float]:
        """The values given for controller ``name`` (gain -> value)."""
        return dict(dict(self.values).get(name, ()))

    @staticmethod
    def from_tables(tables: dict[str, dict[str, float]]) -> UserGains:
        return UserGains(tuple(sorted((n, tuple(sorted(t.items()))) for n, t in tables.items() if t)))

    def as_tables(self) -> dict[str, dict[str, float]]:
        return {name: dict(items) for name, items in self.values}


@dataclass(frozen=True)
class Gains:
    """Every controller's gains; each controller reads the tables it needs."""

    super_twisting: SuperTwisting = field(default_factory=SuperTwisting)
    smc: SMC = field(default_factory=SMC)
    pd: PDGains = field(default_factory=PDGains)
    altitude: AltitudeGains = field(default_factory=AltitudeGains)
    yaw: YawGains = field(default_factory=YawGains)
    pid: PIDGains = field(default_factory=PIDGains)
    controllers: UserGains = field(default_factory=UserGains)
