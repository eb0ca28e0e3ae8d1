"""``stviz serve``: the viser page. GUI callbacks post intents; a render thread draws snapshots.

Nothing here computes physics or control: the ``SimLoop`` steps ``stviz.sim``.
"""

from __future__ import annotations

import contextlib
import io
import re
import socket
import sys
import threading
import time
import zipfile
from dataclasses import dataclass
from typing import Any

import numpy as np
import viser
import viser.uplot as uplot
from numpy.typing import NDArray

from stviz._jit import interpreted_active
from stviz.app import scene as sc
from stviz.app import warmup
from stviz.app.classroom import Classroom, class_urls
from stviz.app.lesson_panel import LessonPanel, add_shortcuts, fired_events
from stviz.app.loop import (
    PLOT_COLUMNS,
    SPEEDS,
    LoadPreset,
    Pause,
    Play,
    Reset,
    SetCompare,
    SetController,
    SetField,
    SetLoop,
    SetMetricsFrom,
    SetSpeed,
    SimLoop,
    Snapshot,
    Step,
    analyse,
    live_duration_problem,
)
from stviz.conditions import AxisReport
from stviz.control import REGISTRY, is_plugin
from stviz.disturbance import WIND_MODELS
from stviz.errors import UserError
from stviz.presets import (
    MAX_PRESET_BYTES,
    Preset,
    PresetError,
    builtin_presets,
    field_value,
    load_preset,
    parse_toml,
    preset_from_dict,
    to_toml,
)
from stviz.sim import TRACE_COLUMNS

RENDER_HZ = 20.0
#: width (px) of the plots panel in the presentation layout: readable across a room on 1920x1080
PRESENT_PLOTS_WIDTH = 760
PC = {c: i for i, c in enumerate(PLOT_COLUMNS)}
#: the notice lines with no notice: two lines of no-break space keep their height, so a notice
#: that appears (a run finishing, an upload refused: two lines in the panel) does not push the
#: controls below it down under the cursor
_NO_NOTICE = "\u00a0  \n\u00a0"


@dataclass(frozen=True)
class SliderSpec:
    """A GUI slider bound to a preset field."""

    key: str
    label: str
    lo: float
    hi: float
    step: float
    hint: str


def _st_sliders(axis: str) -> list[SliderSpec]:
    p = f"super_twisting.{axis}"
    return [
        SliderSpec(f"{p}.k1", "k1 (1/s³)", 0.0, 10.0, 0.01, "surface gain on position error e1"),
        SliderSpec(f"{p}.k2", "k2 (1/s²)", 0.0, 15.0, 0.01, "surface gain on velocity error e2"),
        SliderSpec(f"{p}.k3", "k3 (1/s)", 0.0, 15.0, 0.01, "surface gain on acceleration error e3"),
        SliderSpec(
            f"{p}.g1", "g1 (m½/s^2.5)", 0.0, 60.0, 0.01, "super-twisting gain on |s|^½ sign(s) (eq 34)"
        ),
        SliderSpec(f"{p}.g2", "g2 (m/s⁵)", 0.0, 150.0, 0.01, "super-twisting gain on ∫sign(s) (eq 34)"),
        SliderSpec(
            f"{p}.k0",
            "k0 (1/s⁴)",
            0.0,
            5.0,
            0.01,
            "integral surface: gain on ∫e1, removes a steady force's offset",
        ),
    ]


GAIN_TABS: dict[str, list[SliderSpec]] = {
    "x": [
        *_st_sliders("x"),
        SliderSpec("smc.x.gain", "SMC K (m/s⁴)", 0.0, 400.0, 1.0, "first-order SMC switching gain"),
        SliderSpec("smc.x.eps", "SMC ε (m/s³)", 0.01, 5.0, 0.01, "tanh boundary layer (smc-tanh)"),
    ],
    "y": [
        *_st_sliders("y"),
        SliderSpec("smc.y.gain", "SMC K (m/s⁴)", 0.0, 400.0, 1.0, "first-order SMC switching gain"),
        SliderSpec("smc.y.eps", "SMC ε (m/s³)", 0.01, 5.0, 0.01, "tanh boundary layer (smc-tanh)"),
    ],
    "PD": [
        SliderSpec("pd.x.kp", "x kp (1/s²)", 0.0, 10.0, 0.01, "PD position gain, x"),
        SliderSpec("pd.x.kd", "x kd (1/s)", 0.0, 10.0, 0.01, "PD velocity gain, x"),
        SliderSpec("pd.y.kp", "y kp (1/s²)", 0.0, 10.0, 0.01, "PD position gain, y"),
        SliderSpec("pd.y.kd", "y kd (1/s)", 0.0, 10.0, 0.01, "PD velocity gain, y"),
        SliderSpec("pd.attitude.kp", "att kp (1/s²)", 0.0, 800.0, 1.0, "attitude loop ωn²"),
        SliderSpec("pd.attitude.kd", "att kd (1/s)", 0.0, 80.0, 0.1, "attitude loop 2ζωn"),
    ],
    "PID": [
        SliderSpec("pid.x.kp", "x kp (1/s²)", 0.0, 10.0, 0.01, "PID position gain, x"),
        SliderSpec("pid.x.ki", "x ki (1/s³)", 0.0, 5.0, 0.01, "PID position integral gain, x"),
        SliderSpec(
            "pid.x.kd", "x kd (1/s)", 0.0, 10.0, 0.01, "PID velocity gain, x (on the measured velocity)"
        ),
        SliderSpec("pid.y.kp", "y kp (1/s²)", 0.0, 10.0, 0.01, "PID position gain, y"),
        SliderSpec("pid.y.ki", "y ki (1/s³)", 0.0, 5.0, 0.01, "PID position integral gain, y"),
        SliderSpec(
            "pid.y.kd", "y kd (1/s)", 0.0, 10.0, 0.01, "PID velocity gain, y (on the measured velocity)"
        ),
        SliderSpec("pid.attitude.kp", "att kp (1/s²)", 0.0, 800.0, 1.0, "attitude loop gain"),
        SliderSpec("pid.attitude.ki", "att ki (1/s³)", 0.0, 5000.0, 1.0, "attitude integral gain"),
        SliderSpec(
            "pid.attitude.kd", "att kd (1/s)", 0.0, 80.0, 0.1, "attitude rate gain (on the measured rate)"
        ),
        SliderSpec("pid.attitude.max_tilt_deg", "max tilt (deg)", 5.0, 80.0, 1.0, "tilt command limit"),
    ],
    "z, yaw": [
        SliderSpec("altitude.kp", "z kp (1/s²)", 0.0, 30.0, 0.1, "altitude PD k_Pz (eq 12)"),
        SliderSpec("altitude.kd", "z kd (1/s)", 0.0, 30.0, 0.1, "altitude PD k_Dz (eq 12)"),
        SliderSpec("yaw.a1", "a_ψ1 (N m s/rad)", 0.0, 2.0, 0.01, "yaw rate gain (eq 14)"),
        SliderSpec("yaw.a2", "a_ψ2 (N m/rad)", 0.0, 2.0, 0.01, "yaw error gain (eq 14)"),
    ],
}

DISTURBANCE_SLIDERS = [
    SliderSpec("wind.speed", "wind L (m/s)", 0.0, 15.0, 0.1, "wind amplitude L: the paper's L"),
    SliderSpec(
        "wind.direction_deg",
        "wind dir (deg)",
        -180.0,
        180.0,
        1.0,
        "direction the wind blows towards, from +x",
    ),
    SliderSpec(
        "matched.amplitude", "matched τ (N m)", 0.0, 0.3, 0.001, "matched torque amplitude (roll, pitch)"
    ),
    SliderSpec("matched.frequency", "matched ω (rad/s)", 0.0, 5.0, 0.01, "matched torque angular frequency"),
    SliderSpec("matched.bias", "matched bias (N m)", -0.2, 0.2, 0.001, "constant matched torque"),
]

#: what the controllers see (``[sensors]``); a change starts a new run (the same seed: the same noise)
SENSOR_SLIDERS = [
    SliderSpec("sensors.position_std", "position σ (m)", 0.0, 2.0, 0.01, "position noise std per axis"),
    SliderSpec("sensors.position_rate_hz", "position rate (Hz)", 0.0, 50.0, 1.0, "position fixes per second, held between (0 = every control step)"),
    SliderSpec("sensors.velocity_std", "velocity σ (m/s)", 0.0, 1.0, 0.01, "velocity noise std per axis"),
    SliderSpec("sensors.attitude_std_deg", "attitude σ (deg)", 0.0, 5.0, 0.05, "roll, pitch, yaw noise std"),
    SliderSpec("sensors.rate_std_deg", "rate σ (deg/s)", 0.0, 20.0, 0.1, "body rate noise std"),
    SliderSpec("sensors.latency_ms", "latency (ms)", 0.0, 200.0, 5.0, "measurement to control delay, rounded to whole control periods"),
]  # fmt: skip


def _get(preset: Preset, key: str) -> Any:
    return field_value(preset, key)


def plugin_tabs() -> dict[str, list[SliderSpec]]:
    """A Gains tab per plug-in controller with tunables: a slider per gain, its range and unit its own."""
    return {
        name: [
            SliderSpec(
                f"controllers.{name}.{k}",
                f"{k} ({unit})" if unit else k,
                lo,
                hi,
                (hi - lo) / 1000,
                f"{name}: {k}, from {lo:g} to {hi:g} {unit}",
            )
            for k, (lo, hi, _, unit) in cls.tunables.items()
        ]
        for name, cls in REGISTRY.items()
        if is_plugin(name) and cls.tunables
    }


def analysis_markdown(report: dict[str, AxisReport]) -> list[str]:
    """Markdown lines of the analysis panel: Hurwitz, and super-twisting's conditions labelled by kind."""
    lines = ["| axis | surface p³+k3p²+k2p+k1 | verdict |", "|---|---|---|"]
    for axis, r in report.items():
        lines.append(f"| {axis} | {r.hurwitz.describe()} | **{r.verdict()}** |")
    lines += ["", "| axis | condition | kind | | numbers |", "|---|---|---|---|---|"]
    for axis, r in report.items():
        for c in r.conditions:
            who = "" if c.controller == "super-twisting" else f" ({c.controller})"
            lines.append(f"| {axis} | {c.name}{who} | {c.kind} | {'✓' if c.holds else '✗'} | {c.detail} |")
    notes = []
    for axis, r in report.items():
        flown = f"{r.l2_flown:.3g}" if r.l2_flown is not None else "—"
        absorb = f"; a bias is absorbed in ≈ {r.bias_absorption_s:.2g} s" if r.bias_absorption_s else ""
        notes.append(f"{axis}: ℓ2 = {r.l2_preset:.3g} m/s⁵ from the matched torque, {flown} flown{absorb}")
    lines += [
        "",
        "ℓ2 bounds the rate of the perturbation of ṡ. From the preset: κ·max|τ̇| of the matched torque; "
        "flown: estimated from a headless super-twisting flight (ṡ − ν, 99th percentile, from the metrics "
        "window's start, at least 2 s). " + " · ".join(notes) + ". Moreno–Osorio's bound is conservative: "
        "it can fail where the flight is fine.",
    ]
    return lines


def check_port_free(host: str, port: int) -> None:
    """Fail loudly if ``host:port`` is taken (viser alone would quietly take the next port)."""
    with socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as the server will: TIME_WAIT is free
        try:
            s.bind((host, port))
        except OSError as err:
            raise UserError(
                f"--port: {host}:{port} is not available ({err.strerror}); choose another with --port"
            ) from None


def _pad(text: str, width: int) -> str:
    """The figure spaces (each the width of a digit) that right-align ``text`` in ``width`` characters."""
    return "\u2007" * max(0, width - len(text))


class Dashboard:
    """The viser server, its GUI and scene, a render thread, and the ``SimLoop`` it drives."""

    def __init__(
        self,
        preset: Preset,
        host: str = "127.0.0.1",
        port: int = 8080,
        verbose: bool = False,
        mavlink: Any = None,
        publisher: Any = None,
        classroom: bool = False,
        lesson: Any = None,
        present: bool = False,
    ) -> None:
        """``mavlink``: a ``MavlinkLink`` to mirror (opened here); ``publisher``: a ``SimPublisher``;
        ``classroom``: only the teacher's token steers (``stviz.app.classroom``); ``lesson``: a
        ``stviz.lessons.Lesson`` to step through; ``present``: the big-screen layout (plots in a
        wide panel beside the scene)."""
        self.present = present
        check_port_free(host, port)
        # the server first: the page loads in the browser while the rest is built (its state
        # reaches a page that connected early as it is added), and the classroom's guard
        # is in place before any page can ask for anything
        self.server = viser.ViserServer(host=host, port=port, verbose=verbose)
        self.host, self.port = host, self.server.get_port()
        self.classroom = Classroom(self.server) if classroom else None
        self.loop = SimLoop(preset)
        self._conditions_cache: tuple[Preset, float, bool, list[str]] | None = None
        self.server.gui.configure_theme(
            show_share_button=False, control_width="large", brand_color=(31, 119, 180)
        )
        self.server.scene.set_up_direction("+z")
        self._stop = threading.Event()
        self._vehicles: dict[str, viser.FrameHandle] = {}
        self._trails: dict[str, Any] = {}
        self._version = -1
        self._epoch = -1
        self._last_notice = ""
        self._notice_seq = 0
        self._toasts: list[Any] = []
        self._recorder: Any = None
        self._recorded_s = 0.0
        self._last_t = 0.0
        self.frames_rendered = 0
        self._events_seen: tuple[int, int] = (0, 0)  # (flight, timed events fired) the sliders show
        self._build_gui()
        self.lesson_panel = LessonPanel(self.server, self.loop, lesson, self._show_step) if lesson else None
        self.shortcuts = add_shortcuts(self.server, self.loop, self.lesson_panel)
        if self.lesson_panel is not None:
            self.lesson_panel.go(0)
        self._build_static_scene(preset)
        self.loop.add_listener(self._on_notice)
        self.loop.add_preview_listener(self._on_preview)
        self.server.on_client_connect(self._on_connect)
        self.vehicle_panel = None
        if mavlink is not None:
            from stviz.app.vehicle_panel import LiveVehiclePanel

            self.vehicle_panel = LiveVehiclePanel(
                self.server, mavlink, lambda: self.loop.preset, self._on_notice, lambda: self.scale_sl.value
            )
        self.publisher = publisher
        self.warmup: Any = None  #: a ``stviz.app.warmup.KernelWarmup`` while serve() flies interpreted

    # --- lifecycle --------------------------------------------------------------
    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}"

    def start(self) -> None:
        self.loop.start()
        self._threads = [threading.Thread(target=self._render_loop, daemon=True, name="stviz-render")]
        if self.publisher is not None:
            self._threads.append(
                threading.Thread(target=self._publish_loop, daemon=True, name="stviz-publish")
            )
        for t in self._threads:
            t.start()

    def stop(self) -> None:
        """Stop threads, close the vehicle link and publisher (flushing recordings), free the port."""
        if self.warmup is not None:
            self.warmup.stop()
        warmup.remember_signatures()
        self._stop.set()
        self.loop.stop()
        for t in getattr(self, "_threads", []):
            t.join(timeout=5)
        if self.vehicle_panel is not None:
            self.vehicle_panel.stop()
        if self.publisher is not None:
            self.publisher.close()
        self.server.stop()

    def _publish_loop(self) -> None:
        """Send the first flight as a MAVLink vehicle (the publisher rate-limits each message)."""
        while not self._stop.wait(0.01):
            snap = self.loop.snapshot()
            try:
                f = snap.flights[0] if snap.flights else None
                if f is not None and np.all(np.isfinite(f.state)):
                    self.publisher.publish(f.t, f.state, armed=snap.playing and f.status == "running")
                else:  # nothing sane to send (a diverged run): keep answering the ground station
                    self.publisher.poll()
            except OSError as err:  # a ground station that went away must not stop the dashboard
                self._on_notice("warning", f"MAVLink output: {err}")
                time.sleep(1.0)

    # --- GUI --------------------------------------------------------------------
    def _post(self, intent: Any) -> Any:
        """A GUI callback: post only for a person's change (programmatic sets have no client)."""

        def cb(event: viser.GuiEvent) -> None:  # type: ignore[type-arg]
            if event.client is None:
                return
            self.loop.post(intent(event) if callable(intent) else intent)

        return cb

    def _build_gui(self) -> None:
        gui = self.server.gui
        p = self.loop.preset
        gui.add_markdown(
            "**stviz**: super-twisting vs the paper's PD and the PID practitioners fly, on the paper's cubic path."
        )
        self.status_md = gui.add_markdown("starting…")
        self.legend_md = gui.add_markdown("")
        self.notice_md = gui.add_markdown(_NO_NOTICE)

        with gui.add_folder("Run"):
            names = list(builtin_presets())
            self.preset_dd = gui.add_dropdown(
                "Preset", names, initial_value=p.name if p.name in names else names[0],
                hint="load a built-in preset: gains, vehicle, path and disturbances",
            )  # fmt: skip
            self.preset_dd.on_update(self._on_preset)
            self.controller_dd = gui.add_dropdown(
                "Controller", list(REGISTRY), initial_value=self.loop.primary,
                hint="pd: the paper's kind of baseline, no integral (its gains are unpublished); pid: the cascade PX4 and "
                "ArduPilot fly; super-twisting: the paper's; smc-sign / smc-tanh: first-order sliding mode on the same surface",
            )  # fmt: skip
            self.controller_dd.on_update(self._post(lambda e: SetController(e.target.value)))
            buttons = gui.add_button_group("Play / pause / step / reset", ("Play", "Pause", "Step", "Reset"))
            buttons.on_click(
                self._post(
                    lambda e: {"Play": Play(), "Pause": Pause(), "Step": Step(), "Reset": Reset()}[
                        e.target.value
                    ]
                )
            )
            self.buttons = buttons
            self.speed_dd = gui.add_dropdown(
                "Speed", [f"{s:g}x" for s in SPEEDS], initial_value="1x",
                hint="simulated seconds per wall-clock second",
            )  # fmt: skip
            self.speed_dd.on_update(self._post(lambda e: SetSpeed(float(e.target.value[:-1]))))
            self.loop_cb = gui.add_checkbox("Loop at end", False, hint="start again when the run ends")
            self.loop_cb.on_update(self._post(lambda e: SetLoop(e.target.value)))
            self.follow_cb = gui.add_checkbox(
                "Camera follows vehicle", False, hint="keep the first vehicle centred"
            )
            self.scale_sl = gui.add_slider(
                "Model scale", 1.0, 8.0, 0.5, 3.0, hint="drawing scale of the vehicles only"
            )
            self.scale_sl.on_update(lambda e: self._rebuild_vehicles())

        with gui.add_folder("Compare"):
            gui.add_markdown(
                "Fly several controllers side by side on the same disturbance realisation, each with the "
                "preset's **hand-picked** gains (Tune fairly, then Load all tuned, to compare tuned ones)."
            )
            self.compare_cb = gui.add_checkbox(
                "Compare mode", False, hint="fly the ticked controllers together"
            )
            self.compare_pick = {
                n: gui.add_checkbox(n, n in ("pd", "pid", "super-twisting"), hint=REGISTRY[n].summary)
                for n in REGISTRY
            }
            for h in (self.compare_cb, *self.compare_pick.values()):
                h.on_update(self._post(lambda e: self._compare_intent()))

        self.sliders: dict[str, Any] = {}
        with gui.add_folder("Gains"):
            tabs = gui.add_tab_group()
            for tab_name, specs in GAIN_TABS.items():
                with tabs.add_tab(tab_name):
                    if tab_name in ("x", "y"):
                        st = getattr(p.super_twisting, tab_name)
                        derive = gui.add_checkbox(
                            "derive g1, g2 from L", st.L is not None,
                            hint="Levant's rule of the paper: g1 = 1.5√L, g2 = 1.1L",
                        )  # fmt: skip
                        lsl = gui.add_slider(
                            "L (bound, m/s⁵)", 0.0, 150.0, 0.1, float(st.L if st.L is not None else 10.0),
                            hint="disturbance bound L used by the rule", disabled=st.L is None,
                        )  # fmt: skip
                        self._wire_derive(tab_name, derive, lsl)
                    if tab_name == "PD":
                        gui.add_markdown(
                            "_The paper's kind of baseline: no integral action. The paper publishes no PD "
                            "gains; this cascade is tuned to track as well as super-twisting without disturbance._"
                        )
                    if tab_name == "PID":
                        gui.add_markdown(
                            "_What PX4 and ArduPilot fly: integral action on both loops, anti-windup at the "
                            "tilt and rotor limits, derivative on the measured velocity and rate._"
                        )
                    for spec in specs:
                        self._add_slider(spec, p)
            for tab_name, specs in plugin_tabs().items():  # plug-in controllers: their tunables
                with tabs.add_tab(tab_name):
                    gui.add_markdown(f"_{REGISTRY[tab_name].label}: {REGISTRY[tab_name].summary}._")
                    for spec in specs:
                        self._add_slider(spec, p)
            self.st_disc = gui.add_dropdown(
                "ST discretisation", ["explicit", "implicit"], initial_value=p.super_twisting.discretization,
                hint="eq 34 sampled explicitly (the paper) or implicitly (no discretisation chattering)",
            )  # fmt: skip
            self.st_disc.on_update(
                self._post(lambda e: SetField("super_twisting.discretization", e.target.value))
            )
            self.st_sat = gui.add_checkbox(
                "ST saturated", p.super_twisting.saturated,
                hint="torque held within the rotors' authority, integral frozen while it saturates",
            )  # fmt: skip
            self.st_sat.on_update(
                self._post(lambda e: SetField("super_twisting.saturated", bool(e.target.value)))
            )

        with gui.add_folder("Disturbance"):
            self.wind_dd = gui.add_dropdown("Wind model", list(WIND_MODELS), initial_value=p.wind.model,
                                            hint="wind velocity model (acts through drag)")  # fmt: skip
            self.wind_dd.on_update(self._post(lambda e: SetField("wind.model", e.target.value)))
            for spec in DISTURBANCE_SLIDERS:
                self._add_slider(spec, p)
            self.seed_num = gui.add_number("Seed", p.sim.seed, min=0, max=2**31 - 1, step=1,
                                           hint="seed of the wind and sensor-noise realisations (same for every controller)")  # fmt: skip
            self.seed_num.on_update(self._post(lambda e: SetField("sim.seed", int(e.target.value))))

        with gui.add_folder("Sensors (new run)", expand_by_default=False):
            for spec in SENSOR_SLIDERS:
                self._add_slider(spec, p)

        with gui.add_folder("Analysis"):
            self.metrics_from = gui.add_number(
                "Metrics from (s)", 0.0, min=0.0, max=1e5, step=1.0,
                hint="compute RMSE, max, chatter and effort from this time on (skip the initial transient)",
            )  # fmt: skip
            self.metrics_from.on_update(self._post(lambda e: SetMetricsFrom(float(e.target.value))))
            self.analysis_md = gui.add_markdown("")
        self.plots_folder = self._plots_container()
        self._build_plots()
        from stviz.app.diagnostics_panel import DiagnosticsPanel

        self.diagnostics_panel = DiagnosticsPanel(self.server, self.loop)
        from stviz.app.sweep_panel import SweepPanel

        self.sweep_panel = SweepPanel(
            self.server,
            lambda: self.loop.preset,
            lambda: self.loop.primary,
            self.load_preset,
            self._on_notice,
        )
        from stviz.app.envelope_panel import EnvelopePanel
        from stviz.app.tune_panel import TunePanel

        self.tune_panel = TunePanel(self.server, lambda: self.loop.preset, self.load_preset, self._on_notice)
        self.envelope_panel = EnvelopePanel(self.server, lambda: self.loop.preset, self._on_notice)
        with gui.add_folder("Export"):
            gui.add_button("Download preset (.toml)", icon=viser.Icon.DOWNLOAD,
                           hint="the flight since reset: its start settings and mid-run changes as [[events]]; stviz run --preset FILE reproduces it").on_click(self._export_preset)  # fmt: skip
            gui.add_button("Download run (.csv)", icon=viser.Icon.DOWNLOAD,
                           hint="trace of the flight(s) since reset").on_click(self._export_csv)  # fmt: skip
            gui.add_button("Save recording (.viser)", icon=viser.Icon.DOWNLOAD,
                           hint="viser scene recording since reset, for viser's player").on_click(self._export_recording)  # fmt: skip
            gui.add_button("Save playback (.html)", icon=viser.Icon.DOWNLOAD,
                           hint="one standalone HTML file that replays the flight in a browser").on_click(self._export_html)  # fmt: skip
            up = gui.add_upload_button("Upload preset (.toml)", icon=viser.Icon.UPLOAD,
                                       hint="parsed as TOML only, at most 256 KiB")  # fmt: skip
            up.on_upload(self._on_upload)

    def _add_slider(self, spec: SliderSpec, preset: Preset) -> None:
        value = float(_get(preset, spec.key))
        h = self.server.gui.add_slider(
            spec.label, spec.lo, spec.hi, spec.step, min(max(value, spec.lo), spec.hi), hint=spec.hint
        )
        h.on_update(self._post(lambda e, key=spec.key: SetField(key, float(e.target.value))))
        self.sliders[spec.key] = h

    def _wire_derive(self, axis: str, derive: Any, lsl: Any) -> None:
        def on_derive(event: Any) -> None:
            if event.client is None:
                return
            lsl.disabled = not derive.value
            self.loop.post(SetField(f"super_twisting.{axis}.L", float(lsl.value) if derive.value else None))

        def on_l(event: Any) -> None:
            if event.client is None or not derive.value:
                return
            self.loop.post(SetField(f"super_twisting.{axis}.L", float(lsl.value)))

        derive.on_update(on_derive)
        lsl.on_update(on_l)
        setattr(self, f"derive_{axis}", derive)
        setattr(self, f"L_{axis}", lsl)

    def _compare_intent(self) -> SetCompare:
        return SetCompare(self.compare_cb.value, tuple(n for n, h in self.compare_pick.items() if h.value))

    def _plots_container(self) -> Any:
        """The side bar's Plots folder; for a big screen (``present``), a wide panel docked left."""
        if not self.present:
            return self.server.gui.add_folder("Plots")
        panel = self.server.gui.add_panel()
        tab = panel.add_tab("Plots")
        panel.dock_left()
        panel.set_width(PRESENT_PLOTS_WIDTH)
        return tab

    def _build_plots(self, names: tuple[str, ...] | None = None) -> None:
        """(Re)create the uPlot charts with one series per flown controller.

        uPlot ranges its axes over every series, so controllers not flying get
        no series at all rather than a column of NaN.
        """
        for h in getattr(self, "plots", {}).values():
            h.remove()
        names = names or (self.loop.primary,)
        gui = self.server.gui
        empty = np.zeros(2)
        ctrl = tuple(uplot.Series(label=n, stroke=sc.hex_color(sc.color_of(n)), width=1.5) for n in names)
        t_series = uplot.Series(label="t (s)")
        scales = {"x": uplot.Scale(time=False)}

        def plot(title: str, series: tuple[Any, ...]) -> Any:
            data = tuple(empty for _ in range(1 + len(series)))
            with self.plots_folder:
                return gui.add_uplot(data, (t_series, *series), title=title, aspect=2.0, scales=scales)

        ref = (uplot.Series(label="reference", stroke="#222222", width=1.5, dash=[6, 4]),)
        s_series = (uplot.Series(label="s_x", stroke="#1f77b4"), uplot.Series(label="s_y", stroke="#ff7f0e"))
        self.plots = {
            "x": plot("x vs reference (m)", ref + ctrl),
            "y": plot("y vs reference (m)", ref + ctrl),
            "ex": plot("tracking error e_x (m)", ctrl),
            "ey": plot("tracking error e_y (m)", ctrl),
            "s": plot(f"sliding variable s (m/s³), {names[0]}", s_series),
            "tau": plot("roll torque τ_φ (N m)", ctrl),
        }
        self._plot_names = names

    def _sync_gui(self, preset: Preset) -> None:
        """Show a loaded preset's values (programmatic sets post no intents)."""
        with self.server.atomic():
            for key, h in self.sliders.items():
                h.value = min(max(float(_get(preset, key)), h.min), h.max)
            for axis in ("x", "y"):
                st = getattr(preset.super_twisting, axis)
                getattr(self, f"derive_{axis}").value = st.L is not None
                getattr(self, f"L_{axis}").disabled = st.L is None
                if st.L is not None:
                    getattr(self, f"L_{axis}").value = min(float(st.L), 150.0)
            self.wind_dd.value = preset.wind.model
            self.st_disc.value = preset.super_twisting.discretization
            self.st_sat.value = preset.super_twisting.saturated
            self.seed_num.value = preset.sim.seed
            self.controller_dd.value = preset.controller
            if preset.name in self.preset_dd.options:
                self.preset_dd.value = preset.name
        if self.classroom is not None:  # the L sliders' disabled state was just sent to every page
            self.classroom.lock_all()

    def _show_step(self, step: Any) -> None:
        """Show a lesson step's settings and controllers in the controls (no intents posted)."""
        self._sync_gui(step.preset)
        with self.server.atomic():
            self.compare_cb.value = len(step.controllers) > 1
            for name, h in self.compare_pick.items():
                h.value = name in step.controllers

    def load_preset(self, preset: Preset) -> None:
        """Fly ``preset`` from its start and show its values in the controls."""
        self.loop.post(LoadPreset(preset))
        self._sync_gui(preset)

    def _on_preset(self, event: Any) -> None:
        if event.client is None:
            return
        try:
            preset = load_preset(event.target.value)
        except PresetError as err:
            self._on_notice("error", str(err))
            return
        self.loop.post(LoadPreset(preset))
        self._sync_gui(preset)

    def _on_upload(self, event: Any) -> None:
        f = event.target.value
        try:
            if len(f.content) > MAX_PRESET_BYTES:
                raise PresetError(f"{f.name}: larger than {MAX_PRESET_BYTES // 1024} KiB; not a preset")
            try:
                text = f.content.decode("utf-8")
            except UnicodeDecodeError as err:
                raise PresetError(f"{f.name}: not UTF-8 text (byte {err.start})") from None
            preset = preset_from_dict(parse_toml(text, f.name), f.name)
        except PresetError as err:
            self._on_notice("error", f"upload rejected: {err}")
            return
        self.loop.post(LoadPreset(preset))
        self._sync_gui(preset)
        self._on_notice("info", f"loaded {f.name}")

    # --- notices ------------------------------------------------------------------
    def _on_notice(self, kind: str, text: str) -> None:
        color = {"error": "red", "warning": "yellow", "info": "blue"}.get(kind, "blue")
        self._notice_seq = self.loop.intent_seq  # it describes the run as of this intent
        self._last_notice = f"{kind}: {text}"
        self.notice_md.content = f"**{kind}:** {text}"
        toasts = []
        for client in self.server.get_clients().values():
            toasts.append(
                client.add_notification(kind.capitalize(), text, color=color, auto_close_seconds=12.0)
            )
        self._toasts = toasts

    def _clear_stale_notice(self) -> None:
        """A notice describes the run it was said about: once that run is gone (new flights, a
        reset), the notice line and its pop-ups go too."""
        if not self._last_notice or self.loop.state_seq <= self._notice_seq:
            return
        self._last_notice = ""
        self.notice_md.content = _NO_NOTICE
        for toast in self._toasts:
            with contextlib.suppress(Exception):  # a page that closed meanwhile
                toast.remove()
        self._toasts = []

    def _on_connect(self, client: viser.ClientHandle) -> None:
        if self._last_notice:
            kind, _, text = self._last_notice.partition(": ")
            client.add_notification(kind.capitalize(), text, auto_close_seconds=8.0)

    # --- scene ----------------------------------------------------------------------
    def _build_static_scene(self, preset: Preset) -> None:
        s = self.server.scene
        ref = preset.build_reference()
        path = ref.path(300)
        lo, hi = path.min(axis=0), path.max(axis=0)
        center = (lo + hi) / 2
        size = float(max(hi[0] - lo[0], hi[1] - lo[1], 10.0)) + 10.0
        s.add_grid("/ground", width=size, height=size, cell_size=1.0, section_size=5.0,
                   position=(center[0], center[1], 0.0))  # fmt: skip
        self.ref_path = s.add_line_segments(
            "/reference/path", sc.segments(path), sc.REFERENCE_COLOR, thickness=0.05
        )
        self.ref_point = s.add_icosphere("/reference/point", 0.12, (20, 20, 20), position=tuple(path[0]))
        self.ghost = s.add_line_segments("/preview", sc.segments(path[:2]), sc.GHOST_COLOR, thickness=0.035)
        self.wind_arrow = s.add_arrows(
            "/wind", np.zeros((1, 2, 3)), sc.WIND_COLOR, shaft_radius=0.04, head_radius=0.1, head_length=0.25
        )
        position, look_at = sc.framing(np.vstack([path, preset.initial.position]))
        self.server.initial_camera.position = tuple(position)
        self.server.initial_camera.look_at = tuple(look_at)

    def _refresh_reference(self, preset: Preset) -> None:
        self.ref_path.points = sc.segments(preset.build_reference().path(300))

    def _rebuild_vehicles(self) -> None:
        snap = self.loop.snapshot()
        with self.server.atomic():
            for h in self._vehicles.values():
                h.remove()
            for h in self._trails.values():
                h.remove()
            self._vehicles, self._trails = {}, {}
            arm = snap.preset.vehicle.arm_length
            for i, f in enumerate(snap.flights):
                color = sc.color_of(f.name)
                self._vehicles[f.name] = sc.add_quadrotor(
                    self.server.scene, f"/vehicles/{f.name}", color, arm, self.scale_sl.value
                )
                self._trails[f.name] = self.server.scene.add_line_segments(
                    f"/trails/{f.name}", sc.segments(f.position[None, :]), color, thickness=0.04
                )
                k = self.scale_sl.value  # heights staggered: side by side the labels overlap
                sc.add_vehicle_label(
                    self.server.scene, f"/vehicles/{f.name}", f.name, color, (0.6 + 0.6 * i) * k, 0.15 * k
                )
            self.legend_md.content = sc.legend_markdown(tuple(f.name for f in snap.flights))
            self._refresh_reference(snap.preset)
        self._version = snap.version
        self._epoch = snap.epoch
        self._restart_recording()

    def _frame_cameras(self, snap: Snapshot) -> None:
        """Every page's camera shows the whole path and the vehicles (on new flights and on reset)."""
        path = snap.preset.build_reference().path(100)
        where = [f.position for f in snap.flights if np.all(np.isfinite(f.position))]
        position, look_at = sc.framing(np.vstack([path, *where]) if where else path)
        for client in self.server.get_clients().values():
            with contextlib.suppress(Exception):  # a page that closed meanwhile
                client.camera.position = tuple(position)
                client.camera.look_at = tuple(look_at)

    def _on_preview(self, path: NDArray[np.float64], version: int) -> None:
        self.ghost.points = sc.segments(path)

    # --- render loop ------------------------------------------------------------------
    def _render_loop(self) -> None:
        period = 1.0 / RENDER_HZ
        n = 0
        while not self._stop.is_set():
            t0 = time.perf_counter()
            try:
                self.render(n)
            except Exception as err:  # keep serving; say what went wrong
                self._on_notice("error", f"render failed: {err!r}")
                time.sleep(1.0)
            n += 1
            time.sleep(max(0.0, period - (time.perf_counter() - t0)))

    def render(self, n: int) -> None:
        """Draw one frame: poses every frame, trails and plots at 5 Hz, text at 2 Hz (10 Hz for the first 2 s)."""
        snap = self.loop.snapshot()
        if snap.version != self._version:
            self._rebuild_vehicles()
            snap = self.loop.snapshot()
            self._frame_cameras(snap)
        elif snap.epoch != self._epoch:  # a reset: same vehicles, fresh trails and recording
            self._epoch = snap.epoch
            self._restart_recording()
            self._frame_cameras(snap)
        with self.server.atomic():
            for f in snap.flights:
                h = self._vehicles.get(f.name)
                if h is not None:
                    h.position = f.position
                    h.wxyz = f.quat
            if snap.flights:
                first = snap.flights[0]
                self.ref_point.position = first.ref_position
                base = first.position + np.array([0.0, 0.0, 0.8])
                self.wind_arrow.points = np.array([[base, base + 0.5 * first.wind]])
                if self.follow_cb.value:
                    for client in self.server.get_clients().values():
                        client.camera.look_at = first.position
            if n % 4 == 0:
                for f in snap.flights:
                    if f.name in self._trails and len(f.trail) > 1:
                        self._trails[f.name].points = sc.segments(f.trail)
                self._update_plots(snap)
            if n % 10 == 0 or (n < 2 * RENDER_HZ and n % 2 == 0):  # the first 2 s at 10 Hz: the first frame
                self._update_text(snap)
                self._clear_stale_notice()
                self._show_timed_events()
        if n % 20 == 5:  # 1 Hz, outside the atomic block: it filters whole traces
            self.diagnostics_panel.render()
        if self.vehicle_panel is not None:
            self.vehicle_panel.render(n)
        self._record_frame(snap)
        self.frames_rendered += 1

    def _update_plots(self, snap: Snapshot) -> None:
        names = tuple(f.name for f in snap.flights)
        if names != self._plot_names:
            self._build_plots(names)
        if not snap.flights or len(snap.flights[0].plot) < 2:
            return
        base = snap.flights[0].plot
        n = len(base)
        t = base[:, PC["t"]]

        def col(f: Any, key: str) -> NDArray[np.float64]:
            pl = f.plot
            if len(pl) != n:  # a flight that stopped early: hold its last value (uPlot dislikes NaN)
                idx = np.clip(np.arange(n) - (n - len(pl)), 0, max(len(pl) - 1, 0))
                pl = pl[idx] if len(pl) else np.zeros_like(base)
            if key == "ex":
                return pl[:, PC["x"]] - pl[:, PC["x_ref"]]
            if key == "ey":
                return pl[:, PC["y"]] - pl[:, PC["y_ref"]]
            return pl[:, PC[key]]

        def per_flight(key: str) -> tuple[NDArray[np.float64], ...]:
            return tuple(col(f, key) for f in snap.flights)

        self.plots["x"].data = (t, base[:, PC["x_ref"]], *per_flight("x"))
        self.plots["y"].data = (t, base[:, PC["y_ref"]], *per_flight("y"))
        self.plots["ex"].data = (t, *per_flight("ex"))
        self.plots["ey"].data = (t, *per_flight("ey"))
        self.plots["s"].data = (t, base[:, PC["s_x"]], base[:, PC["s_y"]])
        self.plots["tau"].data = (t, *per_flight("tau_x"))

    def _update_text(self, snap: Snapshot) -> None:
        first = snap.flights[0] if snap.flights else None
        state = "playing" if snap.playing else "paused"
        t = first.t if first else 0.0
        flown = ", ".join(f.name for f in snap.flights)

        def lag(seconds: float) -> str:
            """ms under a second, then seconds: a 3 s stall reads "3.0 s"; 4 digit widths either way."""
            if seconds < 0.9995:
                text, unit = f"{seconds * 1e3:.0f}", "ms"
            else:
                text, unit = (f"{seconds:.1f}" if seconds < 99.95 else f"{seconds:.0f}"), "s"
            return f"{_pad(text, 4)}{text} {unit}"

        # Short lines of constant width (numbers padded with figure spaces): this text changes
        # every frame, and a line that re-wraps would shift every control below it under the cursor.
        self.status_md.content = "  \n".join(
            (
                f"t = {_pad(f'{t:.2f}', 6)}**{t:.2f} s** of {snap.preset.sim.duration:g} s · {state} · "
                f"speed {snap.speed:g}×",
                f"lag {lag(snap.lag_s)} · worst {lag(snap.worst_lag_s)} · preset `{snap.preset.name}`",
                f"flying {flown}",
            )
        )
        lines = self._conditions_lines(snap.preset)
        lines += [
            "",
            "| controller | axis | RMSE m | max m | chatter N m/s | effort |",
            "|---|---|---|---|---|---|",
        ]
        stride = max((getattr(f.sim.trace, "stride", 1) for f in self.loop.flights), default=1)
        if stride > 1:  # a long run: the live trace keeps every stride-th step (bounded memory)
            rate = 1.0 / (stride * snap.preset.sim.control_period)
            lines.append(f"| _metrics from the trace kept at {rate:g} Hz_ | | | | | |")
        for f in snap.flights:
            for axis, m in f.metrics.items():
                lines.append(
                    f"| {f.name} | {axis} | {m.rmse:.4f} | {m.max_abs:.4f} | {m.chattering:.4f} | {m.effort:.4g} |"
                )
            if f.divergence:
                lines.append(f"| {f.name} | — | **{f.divergence}** | | | |")
        self.analysis_md.content = "\n".join(lines)

    def _show_timed_events(self) -> None:
        """When a timed event fires (a lesson's gust at 15 s), or a reset takes it back, its slider
        shows the flight's value. Only then: a person's drag of that slider is never fought."""
        sim = self.loop.flights[0].sim if self.loop.flights else None
        if sim is None:
            return
        seen = (id(sim), fired_events(sim))
        if seen != self._events_seen:
            self._events_seen = seen
            for key in {e.key for e in sim.start.events}:
                h = self.sliders.get(key)
                if h is not None:
                    h.value = min(max(float(_get(sim.preset, key)), h.min), h.max)
        if self.lesson_panel is not None:
            self.lesson_panel.show_fired(sim)

    def _conditions_lines(self, preset: Preset) -> list[str]:
        """The gain-condition tables, recomputed only when the preset or the metrics window changes."""
        start = self.loop.metrics_from
        cached = self._conditions_cache
        flown = not interpreted_active()  # l2 from a flight once the kernel is compiled (warm-up)
        if cached is None or cached[0] is not preset or cached[1] != start or cached[2] != flown:
            cached = (preset, start, flown, analysis_markdown(analyse(preset, start, flown)))
            self._conditions_cache = cached
        return list(cached[3])

    # --- recording and export -------------------------------------------------------
    def _restart_recording(self) -> None:
        """Record the scene from now on (since this reset), dropping the previous recording."""
        self._discard_recording()
        self._recorder = self.server.get_scene_serializer()
        self._recorded_s = 0.0
        self._last_t = 0.0

    def _discard_recording(self) -> None:
        """Unregister the current recorder: a registered one keeps every later message (a leak)."""
        rec, self._recorder = self._recorder, None
        if rec is None:
            return
        ws = self.server._websock_server  # viser has no public "discard"; serialize() is the fallback
        try:
            with ws._record_lock:
                ws._record_handles.remove(rec)
        except (AttributeError, ValueError):
            with contextlib.suppress(AssertionError):
                rec.serialize()

    def _record_frame(self, snap: Snapshot) -> None:
        if self._recorder is None or not snap.flights:
            return
        t = snap.flights[0].t
        dt = t - self._last_t
        if dt > 0:
            self._recorder.insert_sleep(dt)
            self._recorded_s += dt
        self._last_t = t
        if self._recorded_s > 300.0:  # bound memory: keep at most 5 min of flight
            self._restart_recording()

    def _take_recording(self) -> Any:
        """The recording so far (to serialize once); recording goes on in a fresh one."""
        rec, self._recorder = self._recorder, None
        self._restart_recording()
        return rec

    def _export_preset(self, event: Any) -> None:
        preset = self.loop.export_preset()
        flown = ",".join(self.loop.flown) if self.loop.compare else preset.controller  # as the run started
        changes = (
            f"the {len(preset.events)} [[events]] at the end are the changes made during the flight, "
            "each at the control step it took effect (t = k T)"
            if preset.events
            else "nothing was changed during the flight"
        )
        header = (
            f"Exported from the stviz dashboard on {time.strftime('%Y-%m-%d %H:%M:%S')} (from preset {preset.name}).\n"
            "The flight since the last reset: these settings are what it started from at t = 0, and\n"
            f"{changes}.\n"
            f"Reproduce with: stviz run --preset FILE --controller {flown} (bit for bit; --controller all for every one)."
        )
        if event.client is not None:
            safe = re.sub(r"[^A-Za-z0-9._-]+", "_", preset.name).strip("._") or "preset"
            event.client.send_file_download(
                f"{safe}.toml", to_toml(preset, header).encode(), save_immediately=True
            )

    def csv_bytes(self) -> tuple[str, bytes]:
        """The trace(s) since reset: one CSV, or a zip with one per controller in compare mode."""
        with self.loop._lock:
            traces = [(f.name, f.sim.trace.data.copy()) for f in self.loop.flights]

        def csv(data: NDArray[np.float64]) -> bytes:
            buf = io.StringIO()
            np.savetxt(buf, data, delimiter=",", header=",".join(TRACE_COLUMNS), comments="", fmt="%.9g")
            return buf.getvalue().encode()

        if len(traces) == 1:
            return f"{traces[0][0]}-trace.csv", csv(traces[0][1])
        buf = io.BytesIO()
        with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
            for name, data in traces:
                z.writestr(f"{name}/trace.csv", csv(data))
        return "stviz-runs.zip", buf.getvalue()

    def _export_csv(self, event: Any) -> None:
        name, data = self.csv_bytes()
        if event.client is not None:
            event.client.send_file_download(name, data, save_immediately=True)

    def _export_recording(self, event: Any) -> None:
        data = self._take_recording().serialize()
        if event.client is not None:
            event.client.send_file_download("stviz-flight.viser", data, save_immediately=True)

    def _export_html(self, event: Any) -> None:
        html = self._take_recording().as_html()
        if event.client is not None:
            event.client.send_file_download("stviz-flight.html", html.encode(), save_immediately=True)


def run_until_stopped(app: Any, banner: str) -> int:
    """Start ``app`` (``start()``/``stop()``), print ``banner``, serve until Ctrl-C or SIGTERM.

    SIGTERM is turned into KeyboardInterrupt, so both stop the same way: the
    loop threads end, the server closes and the port is free again. SIGINT stops it even
    when started with SIGINT ignored (a shell's ``stviz serve &``), so ``kill -INT`` works.
    """
    import signal

    def on_term(*_: Any) -> None:
        raise KeyboardInterrupt

    with contextlib.suppress(ValueError):  # not the main thread: no signal handler
        signal.signal(signal.SIGTERM, on_term)
        signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        app.start()
        print(banner, flush=True)
        while True:
            time.sleep(0.5)
    except KeyboardInterrupt:
        pass
    finally:
        print("stviz: stopping", flush=True)
        app.stop()
    return 0


def warn_if_public(host: str) -> None:
    if host in ("0.0.0.0", "::", ""):
        print(f"stviz: warning: binding to {host or 'all addresses'} exposes the dashboard to every network "
              "this machine is on", flush=True)  # fmt: skip


def _kernel_ready(made: list[Dashboard], compiled: bool, seconds: float, problem: str | None) -> None:
    """The warm-up's compiled functions are in (``stviz.app.warmup``): previews and the flown l2 follow."""
    if problem or compiled:
        what = f"stviz: kernel compiled and loaded after {seconds:.1f} s"
        print(what + (f" ({problem})" if problem else ""), file=sys.stderr, flush=True)
    for dash in made:
        dash.loop.kernel_ready()


def serve(
    preset_name: str,
    host: str,
    port: int,
    controller: str | None = None,
    mavlink: Any = None,
    publisher: Any = None,
    classroom: bool = False,
    lesson_name: str | None = None,
    present: bool = False,
) -> int:
    """Run the dashboard until Ctrl-C or SIGTERM; returns the exit status."""
    from dataclasses import replace

    from stviz.lessons import load_lesson

    lesson = load_lesson(lesson_name) if lesson_name else None
    preset = lesson.steps[0].preset if lesson else load_preset(preset_name)
    problem = live_duration_problem(preset)
    if problem is not None:
        raise UserError(f"--preset {preset_name}: {problem}")
    if controller:
        preset = replace(preset, controller=controller)
    warn_if_public(host)
    warm = None
    made: list[Dashboard] = []  # the dashboard, once built (the warm-up may finish first)
    if warmup.needed():  # a fresh install: fly interpreted now, compiled when the cache is filled
        source = ["--lesson", lesson_name] if lesson_name else ["--preset", preset_name]
        warm = warmup.KernelWarmup(source, lambda s, problem: _kernel_ready(made, warm.compiling, s, problem))
        warm.start()
        if warm.compiling:
            print(
                "stviz: first run after install: flying interpreted while the kernel compiles in the background",
                file=sys.stderr,
                flush=True,
            )
    try:
        dash = Dashboard(
            preset, host, port, mavlink=mavlink, publisher=publisher,
            classroom=classroom, lesson=lesson, present=present,
        )  # fmt: skip
    except BaseException:
        if warm is not None:
            warm.stop()
        raise
    dash.warmup = warm
    if warm is not None:
        dash.server.on_client_connect(lambda _client: warm.page_seen.set())
    made.append(dash)
    what = f"lesson {lesson.name}" if lesson else f"preset {preset.name}"
    banner = f"stviz dashboard on {dash.url}  ({what}; Ctrl-C stops)"
    if dash.classroom is not None:
        teacher, room = class_urls(host, dash.port, dash.classroom.token)
        banner = f"stviz dashboard, classroom ({what}; Ctrl-C stops)\nteacher: {teacher}\nclass: {room}"
    return run_until_stopped(dash, banner)


__all__ = ["Dashboard", "check_port_free", "run_until_stopped", "serve", "warn_if_public"]
