"""The live vehicle in the dashboard: a MAVLink mirror's pose, telemetry and tracking score.

The link (``stviz.mavlink.link.MavlinkLink``) reads the vehicle in its own
thread; this panel only draws its snapshots and never sends anything itself.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import viser
import viser.uplot as uplot

from stviz.app import scene as sc
from stviz.app.inspector_panel import InspectorPanel, LinkSource
from stviz.errors import UserError
from stviz.mavlink.link import MavlinkLink
from stviz.mavlink.tracking import ReferenceAnchor, arming_anchor, reference_positions, tracking_metrics
from stviz.presets import Preset

LIVE_COLOR = (225, 150, 20)
STALE_COLOR = (150, 150, 150)
RETRY_S = 5.0
PLOT_SECONDS = 60.0


class LiveVehiclePanel:
    """Scene nodes, GUI and tracking for one MAVLink link; ``render(n)`` each dashboard frame."""

    def __init__(
        self,
        server: viser.ViserServer,
        link: MavlinkLink,
        preset: Callable[[], Preset],
        notify: Callable[[str, str], None],
        scale: Callable[[], float],
    ) -> None:
        self.server, self.link, self._preset, self._notify, self._scale = server, link, preset, notify, scale
        self.anchor: ReferenceAnchor | None = None
        self._last_link_state = "waiting"
        self._stale_drawn: bool | None = None
        self._open_error: str | None = None
        self._stop = threading.Event()
        self._build()
        self._open()

    # --- link lifecycle ---------------------------------------------------------
    def _open(self) -> None:
        try:
            self.link.start()
            self._open_error = None
        except UserError as err:  # e.g. a serial device that is not there (yet): keep serving, retry
            self._open_error = str(err)
            self._notify("error", f"vehicle link: {err}; retrying every {RETRY_S:g} s")
            threading.Thread(target=self._retry, daemon=True, name="stviz-link-retry").start()

    def _retry(self) -> None:
        while not self._stop.wait(RETRY_S):
            try:
                self.link.start()
            except UserError as err:
                self._open_error = str(err)
                continue
            self._open_error = None
            self._notify("info", f"vehicle link open: {self.link.spec.describe()}")
            return

    def stop(self) -> None:
        self._stop.set()
        self.link.stop()

    # --- GUI and scene ------------------------------------------------------------
    def _build(self) -> None:
        gui, s = self.server.gui, self.server.scene
        with gui.add_folder("Vehicle (MAVLink)"):
            gui.add_markdown(
                f"Mirroring `{self.link.spec.url}`, read-only: stviz sends only heartbeats, stream-rate "
                "requests and, when asked, a parameter-list request."
            )
            self.telemetry_md = gui.add_markdown("waiting for a heartbeat…")
            self.system_dd = gui.add_dropdown("System", ["(none yet)"], hint="MAVLink system id to follow")
            self.system_dd.on_update(self._on_system)
            self.arm_anchor = gui.add_checkbox(
                "Anchor at arming", True, hint="start the cubic reference where and when the vehicle arms"
            )
            gui.add_button(
                "Start reference here", hint="anchor the cubic reference at the vehicle, now"
            ).on_click(self._on_anchor)
            self.score_md = gui.add_markdown("")
            z = np.zeros(2)
            self.plot = gui.add_uplot(
                (z, z, z, z, z),
                (
                    uplot.Series(label="t (s)"),
                    uplot.Series(label="x", stroke="#e1961e", width=1.5),
                    uplot.Series(label="x_ref", stroke="#222222", dash=[6, 4]),
                    uplot.Series(label="y", stroke="#7b3fbf", width=1.5),
                    uplot.Series(label="y_ref", stroke="#555555", dash=[2, 3]),
                ),
                title="live vehicle vs anchored reference (m)",
                aspect=2.0,
                scales={"x": uplot.Scale(time=False)},
            )
        self.inspector = InspectorPanel(gui, LinkSource(self.link), self._notify)
        self.vehicle = sc.add_quadrotor(s, "/live/vehicle", LIVE_COLOR, 0.225, self._scale())
        self.trail = s.add_line_segments(
            "/live/trail", sc.segments(np.zeros((2, 3))), LIVE_COLOR, thickness=0.04
        )
        self.label = s.add_label("/live/vehicle/label", "vehicle", position=(0.0, 0.0, 0.6))
        self.ref_path = s.add_line_segments(
            "/live/reference", sc.segments(np.zeros((2, 3))), (120, 90, 20), thickness=0.04, visible=False
        )

    def _on_system(self, event: Any) -> None:
        if event.client is None:
            return
        try:
            self.link.select_system(int(str(event.target.value).split()[0]))
        except (UserError, ValueError) as err:
            self._notify("error", str(err))

    def _on_anchor(self, event: Any) -> None:
        st = self.link.state()
        if st.position_enu is None:
            self._notify("warning", "no vehicle position yet: cannot anchor the reference")
            return
        self.set_anchor(ReferenceAnchor.from_sample(time.time(), st.position_enu))

    def set_anchor(self, anchor: ReferenceAnchor) -> None:
        self.anchor = anchor
        ref = self._reference()
        self.ref_path.points = sc.segments(ref.path(200))
        self.ref_path.visible = True
        self._notify("info", f"reference anchored at ({anchor.x:.1f}, {anchor.y:.1f}, {anchor.z:.1f}) m")

    def _reference(self):  # type: ignore[no-untyped-def]
        assert self.anchor is not None
        r = self._preset().reference
        return self.anchor.reference(r.lengths, r.final_time)

    # --- drawing -------------------------------------------------------------------
    def render(self, n: int) -> None:
        st = self.link.state()
        if st.link_state != self._last_link_state:
            if st.link_state == "lost":
                age = st.last_message_age_s or 0.0
                self._notify(
                    "error", f"vehicle link lost: no message for {age:.1f} s; last pose kept, marked stale"
                )
            elif st.link_state == "ok" and self._last_link_state == "lost":
                self._notify("info", "vehicle link recovered")
            self._last_link_state = st.link_state
        if st.position_enu is not None:
            self.vehicle.position = np.asarray(st.position_enu)
            if st.quat_enu_flu is not None:
                self.vehicle.wxyz = np.asarray(st.quat_enu_flu)
        if self._stale_drawn != st.stale:
            self.label.text = "vehicle: STALE (link lost)" if st.stale else f"vehicle {st.system_id or ''}"
            self._stale_drawn = st.stale
        if n % 10 == 0:
            self._update_text(st)
            self.inspector.update()
        if n % 4 == 0:
            self._update_history()

    def _update_text(self, st: Any) -> None:
        def fmt(v: Any, spec: str = "", unit: str = "") -> str:
            return "–" if v is None else f"{v:{spec}}{unit}"

        if self._open_error:
            self.telemetry_md.content = f"**link error:** {self._open_error}"
            return
        rates = ", ".join(
            f"{k} {v:.0f}" for k, v in sorted(st.message_rates_hz.items(), key=lambda kv: -kv[1])[:5]
        )
        state = {"ok": "ok", "lost": "**LOST**", "waiting": "waiting"}.get(st.link_state, st.link_state)
        self.telemetry_md.content = (
            f"link **{state}** · heartbeat age {fmt(st.heartbeat_age_s, '.1f', ' s')} · "
            f"last message {fmt(st.last_message_age_s, '.1f', ' s')} ago  \n"
            f"{fmt(st.autopilot)} {fmt(st.vehicle_type)} · {'ARMED' if st.armed else 'disarmed'} · "
            f"mode {fmt(st.flight_mode)}  \n"
            f"battery {fmt(st.battery_voltage_v, '.2f', ' V')} ({fmt(st.battery_remaining_pct, '.0f', ' %')}) · "
            f"GPS {fmt(st.gps_fix)} ({fmt(st.gps_satellites)} sats) · reboots {st.reboots} · "
            f"bad packets {st.bad_packets}  \nrates (Hz): {rates or '–'}"
        )
        options = [f"{sid} {label}" for sid, label in sorted(st.seen_systems.items())] or ["(none yet)"]
        if tuple(options) != tuple(self.system_dd.options):
            self.system_dd.options = options
            if len(st.seen_systems) > 1:
                self._notify(
                    "warning", f"{len(st.seen_systems)} vehicles on this link; following {st.system_id}"
                )
        chosen = next((o for o in options if o.split()[0] == str(st.system_id)), None)
        if chosen is not None and self.system_dd.value != chosen:
            self.system_dd.value = chosen

    def _update_history(self) -> None:
        h = self.link.pose_history()
        if len(h.t_unix) < 2:
            return
        keep = h.t_unix >= h.t_unix[-1] - PLOT_SECONDS * 10
        self.trail.points = sc.segments(h.pos_enu[keep][-1200:])
        if self.anchor is None and self.arm_anchor.value:
            a = arming_anchor(h.t_unix, h.pos_enu, h.armed)
            if a is not None:
                self.set_anchor(a)
        if self.anchor is None:
            self.score_md.content = (
                "_No reference anchor yet: arm the vehicle or press “Start reference here”._"
            )
            return
        ref = self._reference()
        recent = h.t_unix >= max(self.anchor.t0, h.t_unix[-1] - PLOT_SECONDS)
        t = h.t_unix[recent]
        if len(t) < 2:
            return
        tr = t - self.anchor.t0
        refs = reference_positions(t, self.anchor, ref)
        self.plot.data = (tr, h.pos_enu[recent, 0], refs[:, 0], h.pos_enu[recent, 1], refs[:, 1])
        since = h.t_unix >= self.anchor.t0
        if np.count_nonzero(since) >= 2:
            m = tracking_metrics(h.t_unix[since], h.pos_enu[since], self.anchor, ref)
            rows = " · ".join(f"{a}: RMSE {m[a].rmse:.3f} m, max {m[a].max_abs:.3f} m" for a in ("x", "y"))
            self.score_md.content = f"**tracking since the anchor** ({tr[-1]:.0f} s): {rows}"
