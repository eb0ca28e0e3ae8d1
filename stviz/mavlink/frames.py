"""MAVLink NED / body FRD  <->  scene ENU / body FLU, in one tested place (pure numpy, no pymavlink).

Frames
------
MAVLink (PX4 and ArduPilot alike) reports positions in a local **NED** world frame (x north,
y east, z down) and attitude as the rotation of the **FRD** body (x forward, y right, z down)
into NED. The scene (``stviz.model``) uses an **ENU** world (x east, y north, z up) and a
**FLU** body (x forward, y left, z up). Both pairs are right-handed.

Vectors
    v_enu = T · v_ned,   T = [[0, 1, 0], [1, 0, 0], [0, 0, -1]]      i.e. (n, e, d) -> (e, n, -d)
    v_frd = T_b · v_flu, T_b = diag(1, -1, -1)

Both T and T_b are proper rotations (det = +1), each by 180°: T about the axis (1, 1, 0)/√2,
T_b about x. Each is its own inverse, so the same maps also go back (ENU -> NED, FLU -> FRD).

Attitude
    With R_ned_frd the body->world matrix MAVLink describes (v_ned = R_ned_frd · v_frd),
    v_enu = T · v_ned = T · R_ned_frd · v_frd = T · R_ned_frd · T_b · v_flu, hence

        R_enu_flu = T · R_ned_frd · T_b.

    As quaternions (w, x, y, z), with q_T = (0, 1/√2, 1/√2, 0) and q_Tb = (0, 1, 0, 0):

        q_enu_flu = q_T ⊗ q_ned_frd ⊗ q_Tb.

    Because q_T⁻¹ = -q_T and q_Tb⁻¹ = -q_Tb, the same product maps back (an involution).

Euler angles (ZYX, R = Rz(yaw) · Ry(pitch) · Rx(roll), as MAVLink ATTITUDE and ``stviz.model``)
    T = Rz(π/2) · T_b, T_b commutes with Rx, and conjugation by T_b = Rx(π) flips the sign of
    rotations about y and z: T_b Rz(ψ) T_b = Rz(-ψ), T_b Ry(θ) T_b = Ry(-θ). So

        T · Rz(ψ) Ry(θ) Rx(φ) · T_b = Rz(π/2) · T_b Rz(ψ) T_b · T_b Ry(θ) T_b · Rx(φ)
                                    = Rz(π/2 - ψ) · Ry(-θ) · Rx(φ),

    i.e. roll_enu = roll, pitch_enu = -pitch, yaw_enu = π/2 - yaw (wrapped to (-π, π]); pitch
    stays in [-π/2, π/2], so this is again a valid ZYX triple. Nose north (NED yaw 0) is ENU yaw
    +90°; nose east (NED yaw +90°) is ENU yaw 0. A positive roll lowers the right wing in both
    conventions (FRD +y = FLU -y).

Geodetic
    ``global_to_local_enu`` is a flat-earth (equirectangular) projection around a home point on
    a sphere of the WGS-84 equatorial radius: fine for the few km a flight log covers (error
    ~d²/R, about 1 cm at 300 m), not near the poles.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "EARTH_RADIUS_M",
    "T_FLU_FRD",
    "T_NED_ENU",
    "enu_to_ned",
    "euler_enu_to_ned",
    "euler_ned_to_enu",
    "euler_zyx_from_quat",
    "global_to_local_enu",
    "local_enu_to_global",
    "ned_to_enu",
    "quat_enu_flu_to_ned_frd",
    "quat_from_euler_zyx",
    "quat_multiply",
    "quat_ned_frd_to_enu_flu",
    "quat_to_matrix",
    "wrap_pi",
]

EARTH_RADIUS_M = 6378137.0
"""WGS-84 equatorial radius (m)."""

T_NED_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
"""T: v_enu = T @ v_ned (and v_ned = T @ v_enu)."""
T_NED_ENU.setflags(write=False)

T_FLU_FRD = np.diag([1.0, -1.0, -1.0])
"""T_b: v_frd = T_b @ v_flu (and v_flu = T_b @ v_frd)."""
T_FLU_FRD.setflags(write=False)

_S = math.sqrt(0.5)
_Q_T = np.array([0.0, _S, _S, 0.0])  # quaternion of T (180° about (1, 1, 0)/√2)
_Q_TB = np.array([0.0, 1.0, 0.0, 0.0])  # quaternion of T_b (180° about x)


def _scalar_or_array(a: NDArray[np.float64]) -> float | NDArray[np.float64]:
    return float(a) if a.ndim == 0 else a


def wrap_pi(angle: ArrayLike) -> float | NDArray[np.float64]:
    """Wrap angles (rad) to (-pi, pi]."""
    a = np.asarray(angle, dtype=float)
    return _scalar_or_array(math.pi - np.mod(math.pi - a, 2.0 * math.pi))


# --- vectors ------------------------------------------------------------------------------------
def ned_to_enu(v: ArrayLike) -> NDArray[np.float64]:
    """Positions or velocities (n, e, d) -> (e, n, -d); shape (3,) or (N, 3), returns a new array."""
    a = np.asarray(v, dtype=float)
    if a.shape[-1:] != (3,):
        raise ValueError(f"expected shape (3,) or (N, 3), got {a.shape}")
    out = np.empty_like(a)
    out[..., 0] = a[..., 1]
    out[..., 1] = a[..., 0]
    out[..., 2] = -a[..., 2]
    return out


def enu_to_ned(v: ArrayLike) -> NDArray[np.float64]:
    """(e, n, u) -> (n, e, -u): the same permutation as `ned_to_enu` (T is its own inverse)."""
    return ned_to_enu(v)


# --- quaternions --------------------------------------------------------------------------------
def quat_multiply(a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
    """Hamilton product a ⊗ b of quaternions (w, x, y, z); broadcasts over leading axes."""
    p = np.asarray(a, dtype=float)
    q = np.asarray(b, dtype=float)
    w1, x1, y1, z1 = p[..., 0], p[..., 1], p[..., 2], p[..., 3]
    w2, x2, y2, z2 = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ],
        axis=-1,
    )


def _normalise_quat(q: NDArray[np.float64]) -> NDArray[np.float64]:
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(~np.isfinite(n)) or np.any(n < 1e-9):
        raise ValueError("quaternion with zero or non-finite norm")
    q = q / n
    # canonical sign: w >= 0 (q and -q are the same rotation)
    return np.where(q[..., :1] < 0.0, -q, q)


def quat_ned_frd_to_enu_flu(q: ArrayLike) -> NDArray[np.float64]:
    """MAVLink attitude quaternion (w, x, y, z), body FRD -> world NED (ATTITUDE_QUATERNION, PX4
    vehicle_attitude.q) -> quaternion (w, x, y, z) of body FLU -> world ENU.

    Shape (4,) or (N, 4); the result is unit-norm with w >= 0. q_enu_flu = q_T ⊗ q ⊗ q_Tb.
    """
    a = np.asarray(q, dtype=float)
    if a.shape[-1:] != (4,):
        raise ValueError(f"expected shape (4,) or (N, 4), got {a.shape}")
    return _normalise_quat(quat_multiply(quat_multiply(_Q_T, a), _Q_TB))


def quat_enu_flu_to_ned_frd(q: ArrayLike) -> NDArray[np.float64]:
    """Inverse of `quat_ned_frd_to_enu_flu` (the same product: the map is an involution)."""
    return quat_ned_frd_to_enu_flu(q)


def quat_to_matrix(q: ArrayLike) -> NDArray[np.float64]:
    """Unit quaternion(s) (w, x, y, z) -> body->world rotation matrices, shape (3, 3) or (N, 3, 3)."""
    a = _normalise_quat(np.asarray(q, dtype=float))
    w, x, y, z = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    m = np.stack(
        [
            1 - 2 * (y * y + z * z),
            2 * (x * y - w * z),
            2 * (x * z + w * y),
            2 * (x * y + w * z),
            1 - 2 * (x * x + z * z),
            2 * (y * z - w * x),
            2 * (x * z - w * y),
            2 * (y * z + w * x),
            1 - 2 * (x * x + y * y),
        ],
        axis=-1,
    )
    return m.reshape((*a.shape[:-1], 3, 3))


def quat_from_euler_zyx(roll: ArrayLike, pitch: ArrayLike, yaw: ArrayLike) -> NDArray[np.float64]:
    """ZYX Euler angles (rad) -> unit quaternion(s) (w, x, y, z) of R = Rz(yaw)·Ry(pitch)·Rx(roll).

    The same convention as ``stviz.model.quat_from_euler``, vectorised; shape (..., 4), w >= 0.
    """
    r, p, y = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (roll, pitch, yaw)))
    cr, sr = np.cos(r / 2.0), np.sin(r / 2.0)
    cp, sp = np.cos(p / 2.0), np.sin(p / 2.0)
    cy, sy = np.cos(y / 2.0), np.sin(y / 2.0)
    q = np.stack(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ],
        axis=-1,
    )
    return _normalise_quat(q)


def euler_zyx_from_quat(q: ArrayLike) -> tuple[float | NDArray[np.float64], ...]:
    """Unit quaternion(s) (w, x, y, z) -> ZYX (roll, pitch, yaw) rad; pitch in [-pi/2, pi/2]."""
    a = _normalise_quat(np.asarray(q, dtype=float))
    w, x, y, z = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    roll = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return _scalar_or_array(roll), _scalar_or_array(pitch), _scalar_or_array(yaw)


# --- Euler angles -------------------------------------------------------------------------------
def euler_ned_to_enu(
    roll: ArrayLike, pitch: ArrayLike, yaw: ArrayLike
) -> tuple[float | NDArray[np.float64], float | NDArray[np.float64], float | NDArray[np.float64]]:
    """MAVLink ATTITUDE ZYX angles (rad) of the FRD body in NED -> ZYX angles of the FLU body in ENU.

    roll_enu = roll, pitch_enu = -pitch, yaw_enu = pi/2 - yaw; roll and yaw wrapped to (-pi, pi].
    Scalars in, floats out; arrays in, arrays out.
    """
    r, p, y = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (roll, pitch, yaw)))
    return wrap_pi(r), _scalar_or_array(-p), wrap_pi(math.pi / 2.0 - y)


def euler_enu_to_ned(
    roll: ArrayLike, pitch: ArrayLike, yaw: ArrayLike
) -> tuple[float | NDArray[np.float64], float | NDArray[np.float64], float | NDArray[np.float64]]:
    """Inverse of `euler_ned_to_enu` (the same formulas: the map is an involution)."""
    return euler_ned_to_enu(roll, pitch, yaw)


# --- geodetic -----------------------------------------------------------------------------------
def global_to_local_enu(
    lat_deg: ArrayLike,
    lon_deg: ArrayLike,
    alt_m: ArrayLike,
    home_lat: float,
    home_lon: float,
    home_alt: float,
) -> NDArray[np.float64]:
    """Latitude/longitude (deg) and altitude (m) -> local (east, north, up) m around home.

    Flat earth around home (equirectangular, WGS-84 equatorial radius); altitude is taken
    relative to home_alt in whatever datum both are given in. Shape (3,) or (N, 3).
    """
    lat, lon, alt = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (lat_deg, lon_deg, alt_m)))
    dlon = np.mod(lon - home_lon + 180.0, 360.0) - 180.0  # across the antimeridian
    coslat0 = math.cos(math.radians(home_lat))
    east = EARTH_RADIUS_M * coslat0 * np.radians(dlon)
    north = EARTH_RADIUS_M * np.radians(lat - home_lat)
    up = alt - home_alt
    return np.stack([east, north, up], axis=-1)


def local_enu_to_global(
    east: ArrayLike,
    north: ArrayLike,
    up: ArrayLike,
    home_lat: float,
    home_lon: float,
    home_alt: float,
) -> NDArray[np.float64]:
    """Inverse of `global_to_local_enu`: local (east, north, up) m -> (lat deg, lon deg, alt m).

    Shape (3,) or (N, 3); longitude wrapped to [-180, 180).
    """
    e, n, u = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (east, north, up)))
    coslat0 = math.cos(math.radians(home_lat))
    if coslat0 < 1e-9:
        raise ValueError("home latitude at a pole: the flat-earth projection is undefined there")
    lat = home_lat + np.degrees(n / EARTH_RADIUS_M)
    lon = np.mod(home_lon + np.degrees(e / (EARTH_RADIUS_M * coslat0)) + 180.0, 360.0) - 180.0
    alt = home_alt + u
    return np.stack([lat, lon, alt], axis=-1)
