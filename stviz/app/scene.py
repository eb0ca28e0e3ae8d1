"""Scene pieces: the quadrotor model (from ``web_assets/quadrotor.json``), colours, paths."""

from __future__ import annotations

import json
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import viser
from numpy.typing import NDArray

#: one colour per controller, used for its vehicle, trail and plot series
COLORS: dict[str, tuple[int, int, int]] = {
    "pd": (214, 39, 40),
    "super-twisting": (31, 119, 180),
    "smc-sign": (255, 127, 14),
    "smc-tanh": (44, 160, 44),
    "pid": (148, 103, 189),
}
#: plug-in controllers' colours, in the order they registered
PLUGIN_COLORS = ((140, 86, 75), (227, 119, 194), (23, 190, 207), (188, 189, 34), (127, 127, 127))


def color_of(name: str) -> tuple[int, int, int]:
    """A controller's colour: the built-ins' own, a plug-in's by its place in the registry."""
    from stviz.control import REGISTRY, is_plugin

    if name in COLORS:
        return COLORS[name]
    plugins = [n for n in REGISTRY if is_plugin(n)]
    return PLUGIN_COLORS[plugins.index(name) % len(PLUGIN_COLORS)] if name in plugins else (100, 100, 100)


#: each controller's colour by name, for the legend (beside a square of the colour itself)
COLOR_NAMES: dict[str, str] = {
    "pd": "red", "super-twisting": "blue", "smc-sign": "orange", "smc-tanh": "green", "pid": "purple",
}  # fmt: skip
REFERENCE_COLOR = (30, 30, 30)
GHOST_COLOR = (150, 190, 235)
WIND_COLOR = (120, 80, 200)


def asset_dirs() -> list[Path]:
    here = Path(__file__).resolve().parent.parent
    return [d for d in (here / "web_assets", here.parent / "web_assets") if d.is_dir()]


@cache
def quadrotor_geometry() -> dict[str, Any]:
    for d in asset_dirs():
        f = d / "quadrotor.json"
        if f.is_file():
            return json.loads(f.read_text())  # type: ignore[no-any-return]
    raise FileNotFoundError("web_assets/quadrotor.json is missing from the installation")


def hex_color(rgb: tuple[int, int, int]) -> str:
    return "#{:02x}{:02x}{:02x}".format(*rgb)


def add_quadrotor(
    scene: viser.SceneApi, name: str, color: tuple[int, int, int], arm_length: float, scale: float
) -> viser.FrameHandle:
    """A quadrotor under frame ``name``: hub, two arms, four motors and rotors, a front marker.

    Geometry is in body FLU; the frame's pose is the vehicle's. ``scale`` only
    enlarges the drawing so a 0.45 m vehicle stays visible over a 15 m path.
    """
    g = quadrotor_geometry()
    k = arm_length / 0.225 * scale
    frame = scene.add_frame(name, show_axes=False)
    hub = g["hub"]
    scene.add_box(f"{name}/hub", hub["color"], tuple(np.array(hub["size"]) * k))
    arm = g["arm"]
    span = 2 * arm_length * scale
    scene.add_box(f"{name}/arm_x", color, (span, arm["width"] * k, arm["thickness"] * k))
    scene.add_box(f"{name}/arm_y", color, (arm["width"] * k, span, arm["thickness"] * k))
    motor, rotor = g["motor"], g["rotor"]
    arm_l = arm_length * scale
    for i, (x, y) in enumerate(((0.0, -arm_l), (-arm_l, 0.0), (0.0, arm_l), (arm_l, 0.0)), start=1):
        scene.add_cylinder(
            f"{name}/motor{i}", motor["radius"] * k, motor["height"] * k, motor["color"],
            position=(x, y, motor["height"] * k / 2),
        )  # fmt: skip
        scene.add_cylinder(
            f"{name}/rotor{i}", rotor["radius"] * k, rotor["thickness"] * k, rotor["color"],
            opacity=rotor["opacity"], position=(x, y, rotor["height"] * k),
        )  # fmt: skip
    fm = g["front_marker"]
    scene.add_icosphere(f"{name}/front", fm["radius"] * k, fm["color"], position=(arm_l, 0.0, 0.03 * k))
    gear = g["landing_gear"]
    for side in (-1, 1):
        scene.add_box(
            f"{name}/gear{side}", gear["color"], tuple(np.array(gear["size"]) * k),
            position=(side * gear["offset_x"] * k, 0.0, -gear["size"][2] * k / 2),
        )  # fmt: skip
    return frame


def add_vehicle_label(
    scene: viser.SceneApi, frame: str, text: str, color: tuple[int, int, int], height: float, size: float
) -> None:
    """``text`` ``height`` above the vehicle at ``frame``, on a stalk and a disc in its colour.

    viser's labels are black on white (no colour option): the colour is the stalk from the
    vehicle up to the label and the disc (``size`` across, world units) the label stands on.
    """
    stalk = np.array([[[0.0, 0.0, 0.0], [0.0, 0.0, height - size]]])
    scene.add_line_segments(f"{frame}/label_stalk", stalk, color, thickness=0.12 * size)
    disc = np.array([[0.0, 0.0, height - size / 2]])  # its top touches the label's bottom edge
    # viser draws a point point_size in radius (a disc twice as wide, measured in a screenshot)
    scene.add_point_cloud(f"{frame}/label_disc", disc, color, point_size=size / 2, point_shape="circle")
    scene.add_label(
        f"{frame}/label", text, position=(0.0, 0.0, height), anchor="bottom-center", font_screen_scale=1.25
    )


def segments(points: NDArray[np.float64]) -> NDArray[np.float64]:
    """Polyline (n, 3) -> line segments (n-1, 2, 3) for ``add_line_segments``."""
    pts = points[np.all(np.isfinite(points), axis=1)]
    if len(pts) < 2:
        pts = np.zeros((2, 3)) if len(pts) == 0 else np.vstack([pts, pts])
    return np.stack([pts[:-1], pts[1:]], axis=1)


def swatch(rgb: tuple[int, int, int]) -> str:
    """A square of colour ``rgb`` in Markdown (viser's Markdown passes inline HTML)."""
    return f'<span style="color:{hex_color(rgb)}">■</span>'


def legend_markdown(names: tuple[str, ...]) -> str:
    """One line naming each flown vehicle by its colour, and the other lines in the scene."""
    flown = " · ".join(
        f"{swatch(color_of(n))} **{n}** {COLOR_NAMES.get(n) or hex_color(color_of(n))}" for n in names
    )
    return f"{flown} · reference path black · predicted flight light blue"


def framing(points: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """A camera (position, look_at) that shows every point (n, 3), from behind-left and above."""
    pts = points[np.all(np.isfinite(points), axis=1)]
    if len(pts) == 0:
        pts = np.zeros((1, 3))
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    center = (lo + hi) / 2
    radius = max(float(np.linalg.norm(hi - lo)) / 2, 3.0)
    direction = np.array([-0.35, -0.85, 0.55])
    direction /= np.linalg.norm(direction)
    return center + direction * radius * 2.2, center
