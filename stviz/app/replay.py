"""``stviz replay LOG``: a flight log played back in the 3-D scene, with a time slider.

With ``--score`` the preset's reference is drawn where the anchor puts it, with the flight's
score, and beside the flight the paths each chosen controller flies in simulation from the
logged state at the anchor (`stviz.mavlink.scoring`). The MAVLink inspector plots any field of
the log over the 30 s up to the slider (`stviz.app.inspector_panel`).
"""

from __future__ import annotations

import threading
import time
from typing import Any

import numpy as np
import viser
from numpy.typing import NDArray

from stviz.app import scene as sc
from stviz.app.dashboard import check_port_free
from stviz.app.inspector_panel import InspectorPanel, LogSource
from stviz.app.loop import SPEEDS
from stviz.mavlink.logs import FlightLog, summary_of

LOG_COLOR = (128, 60, 170)
REF_COLOR = (40, 40, 40)
SIM_COLORS = ((30, 140, 60), (220, 90, 30), (30, 110, 200), (200, 40, 120), (120, 120, 20))
RENDER_HZ = 20.0


def pose_at(log: FlightLog, t: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Position ENU (3,) interpolated at t (s) and the attitude quaternion (4,) interpolated (nlerp)."""
    pos = np.array([np.interp(t, log.t_pos, log.pos_enu[:, i]) for i in range(3)])
    if len(log.t_att) == 0:
        return pos, np.array([1.0, 0.0, 0.0, 0.0])
    j = int(np.searchsorted(log.t_att, t))
    if j <= 0:
        return pos, log.quat_enu[0]
    if j >= len(log.t_att):
        return pos, log.quat_enu[-1]
    t0, t1 = log.t_att[j - 1], log.t_att[j]
    a = 0.0 if t1 <= t0 else (t - t0) / (t1 - t0)
    q0, q1 = log.quat_enu[j - 1], log.quat_enu[j]
    if float(np.dot(q0, q1)) < 0:  # same rotation, shorter way
        q1 = -q1
    q = (1 - a) * q0 + a * q1
    return pos, q / np.linalg.norm(q)


class ReplayDashboard:
    """A viser page that plays ``log``: vehicle, whole path, trail, time slider, play, speed."""

    def __init__(
        self,
        log: FlightLog,
        host: str = "127.0.0.1",
        port: int = 8080,
        speed: float = 1.0,
        score: tuple[Any, dict[str, Any]] | None = None,
    ) -> None:
        """``score``: (`stviz.mavlink.scoring.ScoredLog`, `simulate_from`'s result), or None."""
        check_port_free(host, port)
        self.log = log
        self.score = score
        self.server = viser.ViserServer(host=host, port=port, verbose=False)
        self.host, self.port = host, self.server.get_port()
        self.server.gui.configure_theme(show_share_button=False, control_width="large")
        self.server.scene.set_up_direction("+z")
        self.t = 0.0
        self.speed = speed
        self.playing = True
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self.frames_rendered = 0
        self._build()

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}"

    def _build(self) -> None:
        log, gui, s = self.log, self.server.gui, self.server.scene
        info = summary_of(log)
        lo, hi = log.pos_enu.min(axis=0), log.pos_enu.max(axis=0)
        center = (lo + hi) / 2
        extent = float(max(hi[0] - lo[0], hi[1] - lo[1], 5.0))
        s.add_grid("/ground", width=extent * 1.4, height=extent * 1.4,
                   cell_size=max(1.0, round(extent / 40)), position=(center[0], center[1], min(0.0, lo[2])))  # fmt: skip
        s.add_line_segments(
            "/log/path", sc.segments(log.pos_enu), (190, 170, 210), thickness=max(0.03, extent / 400)
        )
        scale = max(3.0, extent / 20)
        self.vehicle = sc.add_quadrotor(s, "/log/vehicle", LOG_COLOR, 0.225, scale)
        self.trail = s.add_line_segments(
            "/log/trail", sc.segments(log.pos_enu[:2]), LOG_COLOR, thickness=max(0.05, extent / 250)
        )
        self.server.initial_camera.position = (
            center[0] - 0.6 * extent,
            center[1] - 0.9 * extent,
            center[2] + 0.6 * extent,
        )
        self.server.initial_camera.look_at = tuple(center)

        gui.add_markdown(f"**stviz replay** `{log.path.name}` ({log.kind})")
        counts = ", ".join(
            f"{k} {v}" for k, v in sorted(info["message_counts"].items(), key=lambda kv: -kv[1])[:6]
        )
        gui.add_markdown(
            f"{info['duration_s']:.1f} s · {info['pose_samples']} positions ({log.position_source}) · "
            f"{info['attitude_samples']} attitudes ({log.attitude_source})  \nmost frequent: {counts}"
        )
        self.status_md = gui.add_markdown("")
        self.slider = gui.add_slider("Time (s)", 0.0, max(log.duration_s, 0.1), 0.1, 0.0, hint="drag to seek")
        self.slider.on_update(self._on_seek)
        buttons = gui.add_button_group("Playback", ("Play", "Pause"))
        buttons.on_click(self._on_button)
        self.speed_dd = gui.add_dropdown(
            "Speed", [f"{v:g}x" for v in SPEEDS], initial_value=f"{self._nearest_speed():g}x"
        )
        self.speed_dd.on_update(self._on_speed)
        self.follow = gui.add_checkbox("Camera follows vehicle", False)
        if self.score is not None:
            self._build_score(*self.score)
        self.inspector = InspectorPanel(gui, LogSource(log), self._notify)

    def _build_score(self, scored: Any, sims: dict[str, Any]) -> None:
        gui, s = self.server.gui, self.server.scene
        a = scored.anchor
        grid = np.linspace(0.0, scored.window_s, 400)
        ref = np.array([scored.reference.sample(float(g)).pos for g in grid])
        s.add_line_segments("/score/reference", sc.segments(ref), REF_COLOR, thickness=0.05)
        rows = [
            "| flight | x RMSE (m) | y RMSE (m) | x max (m) | y max (m) |",
            "|---|---:|---:|---:|---:|",
            _score_row("**this log**", scored.metrics),
        ]
        for k, (name, sim) in enumerate(sims.items()):
            color = SIM_COLORS[k % len(SIM_COLORS)]
            s.add_line_segments(f"/score/sim/{name}", sc.segments(sim["pos"][::10]), color, thickness=0.04)
            rows.append(_score_row(f"{name} (simulated, {sim['status']})", sim["metrics"]))
        where = "the vehicle's clock" if scored.anchor_kind == "origin" else "log time"
        gui.add_markdown(
            f"**Score** against the reference anchored at {scored.anchor_kind} "
            f"(t0 = {a.t0:.1f} s on {where}; ({a.x:.1f}, {a.y:.1f}, {a.z:.1f}) m), "
            f"{scored.window_s:g} s:\n\n" + "\n".join(rows)
        )

    def _notify(self, kind: str, text: str) -> None:
        color = {"error": "red", "warning": "yellow", "info": "blue"}.get(kind, "blue")
        for client in self.server.get_clients().values():
            client.add_notification(kind.capitalize(), text, color=color, auto_close_seconds=10.0)

    def _nearest_speed(self) -> float:
        return min(SPEEDS, key=lambda v: abs(v - self.speed))

    def _on_seek(self, event: Any) -> None:
        if event.client is None:
            return
        with self._lock:
            self.t = float(event.target.value)

    def _on_button(self, event: Any) -> None:
        with self._lock:
            self.playing = event.target.value == "Play"
            if self.playing and self.t >= self.log.duration_s:
                self.t = 0.0

    def _on_speed(self, event: Any) -> None:
        with self._lock:
            self.speed = float(event.target.value[:-1])

    def advance(self, wall_dt: float) -> None:
        with self._lock:
            if self.playing:
                self.t = min(self.t + wall_dt * self.speed, self.log.duration_s)
                if self.t >= self.log.duration_s:
                    self.playing = False

    def render(self, n: int) -> None:
        with self._lock:
            t, playing = self.t, self.playing
        pos, q = pose_at(self.log, t)
        with self.server.atomic():
            self.vehicle.position = pos
            self.vehicle.wxyz = q
            if playing:
                self.slider.value = round(t, 1)
            if n % 4 == 0:
                past = self.log.pos_enu[self.log.t_pos <= t]
                if len(past) > 1:
                    self.trail.points = sc.segments(past[-2000:])
                self.inspector.update(t)
                self.status_md.content = (
                    f"t = **{t:.1f} s** of {self.log.duration_s:.1f} s · {'playing' if playing else 'paused'} · "
                    f"{self.speed:g}× · ENU ({pos[0]:.1f}, {pos[1]:.1f}, {pos[2]:.1f}) m"
                )
            if self.follow.value:
                for c in self.server.get_clients().values():
                    c.camera.look_at = pos
        self.frames_rendered += 1

    def _run(self) -> None:
        last = time.perf_counter()
        n = 0
        while not self._stop.is_set():
            now = time.perf_counter()
            self.advance(now - last)
            last = now
            self.render(n)
            n += 1
            time.sleep(max(0.0, 1.0 / RENDER_HZ - (time.perf_counter() - now)))

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, daemon=True, name="stviz-replay")
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if hasattr(self, "_thread"):
            self._thread.join(timeout=5)
        self.server.stop()


def _score_row(name: str, m: dict[str, Any]) -> str:
    return f"| {name} | {m['x'].rmse:.3f} | {m['y'].rmse:.3f} | {m['x'].max_abs:.3f} | {m['y'].max_abs:.3f} |"


def replay(path: str, host: str, port: int, speed: float, score: Any = None) -> int:
    """Serve the replay of the log at ``path`` until Ctrl-C or SIGTERM; ``score`` (preset, anchor,
    controllers) scores it and flies the controllers from the logged state first."""
    from stviz.app.dashboard import run_until_stopped, warn_if_public
    from stviz.mavlink.logs import load_log

    log = load_log(path, fields=True)
    scored = None
    if score is not None:
        from stviz.mavlink.scoring import score_log, simulate_from

        preset, anchor, controllers = score
        s = score_log(log, preset, anchor)
        scored = (s, simulate_from(log, preset, s, list(controllers)))
    warn_if_public(host)
    app = ReplayDashboard(log, host, port, speed, scored)
    return run_until_stopped(
        app, f"stviz replay of {path} on {app.url}  ({log.duration_s:.1f} s; Ctrl-C stops)"
    )
