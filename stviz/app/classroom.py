"""Classroom roles for ``stviz serve --classroom``: the teacher steers, the class watches.

The teacher's URL carries a secret token (``?token=...``). The page served for it sets an
HttpOnly cookie with the token, and the page's websocket handshake sends it back: that is how
the server knows a connection is the teacher's (viser's client drops the page's query string
from its websocket URL). The protection is on the server: every message a connection without
the token sends, other than its own camera and the replies viser asks for, is dropped before
viser's handlers see it, so it changes no GUI value, triggers no callback and reaches no other
viewer. Hiding and disabling the class's controls is only what the class sees.

viser has no public hook for either the HTTP response or incoming messages: this module wraps
the two private entry points (the websockets server's ``process_request`` and
``_handle_incoming_message`` of viser's websocket server), and a test breaks if they move.
"""

from __future__ import annotations

import gc
import hmac
import http.cookies
import secrets
import threading
import urllib.parse
from typing import Any

import viser
from viser import _messages

#: 32 random bytes: 256 bits, twice the issue's floor of 128
TOKEN_BYTES = 32
#: client-to-server messages a class connection may send: its camera, and replies to the server
CLASS_MESSAGES = (
    _messages.ViewerCameraMessage,
    _messages.GetRenderResponseMessage,
    _messages.FileTransferPartAck,
)
#: seconds after connecting at which a class page's controls are (re)locked: the first GUI
#: state may still be arriving when the page connects, and an update for a control the page
#: has not built yet is dropped by the client
LOCK_DELAYS_S = (0.0, 1.0, 3.0, 8.0)
#: folders a class page does not show (actions, not state)
TEACHER_FOLDERS = ("Export", "Tune fairly", "Disturbance envelope", "Sweep", "Lesson steps")


def _websockets_server(server: viser.ViserServer) -> Any:
    """The ``websockets`` Server object under ``server`` (viser keeps it in a local variable)."""
    from websockets.asyncio.server import Server

    port = server.get_port()
    for obj in gc.get_objects():
        if isinstance(obj, Server):
            try:
                if any(s.getsockname()[1] == port for s in obj.sockets):
                    return obj
            except (OSError, RuntimeError):
                continue
    raise RuntimeError(f"viser's websocket server on port {port} not found: viser's internals changed")


class Classroom:
    """Gives connections with the teacher's token the controls, and everyone else a view.

    ``refused`` counts the messages dropped from class connections (tests read it).
    ``lock_class_controls``: disable and hide the class's controls (what they see; the
    server refuses their events either way).
    """

    def __init__(self, server: viser.ViserServer, token: str | None = None) -> None:
        self.server = server
        self.token = token or secrets.token_urlsafe(TOKEN_BYTES)
        self.cookie_name = f"stviz_teacher_{server.get_port()}"
        self.refused = 0
        self.lock_class_controls = True
        self._roles: dict[int, bool] = {}
        self._lock = threading.Lock()
        ws = server._websock_server
        self._ws = ws
        inner = ws._handle_incoming_message

        async def guarded(client_id: Any, message: Any) -> None:
            if isinstance(message, CLASS_MESSAGES) or self.is_teacher(client_id):
                await inner(client_id, message)
                return
            with self._lock:
                self.refused += 1
            self._bounce(client_id, message)

        ws._handle_incoming_message = guarded  # instance attribute: ws_handler looks it up per message
        web = _websockets_server(server)
        serve_page = web.process_request

        def set_cookie(connection: Any, request: Any) -> Any:
            response = serve_page(connection, request) if serve_page is not None else None
            if response is not None and self._token_in(request.path):
                response.headers["Set-Cookie"] = (
                    f"{self.cookie_name}={self.token}; Path=/; HttpOnly; SameSite=Strict"
                )
            return response

        web.process_request = set_cookie
        server.on_client_connect(self._on_connect)
        server.on_client_disconnect(lambda c: self._roles.pop(c.client_id, None))

    # --- who is who ---------------------------------------------------------------
    def _matches(self, value: str | None) -> bool:
        """Constant-time comparison with the token (no early exit on the first wrong byte)."""
        return value is not None and hmac.compare_digest(value.encode(), self.token.encode())

    def _token_in(self, path: str) -> bool:
        query = urllib.parse.urlsplit(path).query
        return any(self._matches(v) for v in urllib.parse.parse_qs(query).get("token", []))

    def is_teacher(self, client_id: Any) -> bool:
        """Whether the connection ``client_id`` sent the teacher's cookie in its handshake."""
        role = self._roles.get(client_id)
        if role is None:
            conn = self._ws._live_connections.get(client_id)
            role = False
            if conn is not None:
                for header in conn.request.headers.get_all("Cookie"):
                    jar = http.cookies.SimpleCookie()
                    try:
                        jar.load(header)
                    except http.cookies.CookieError:
                        continue
                    morsel = jar.get(self.cookie_name)
                    role = role or self._matches(morsel.value if morsel else None)
            self._roles[client_id] = role
        return role

    def teacher_clients(self) -> list[viser.ClientHandle]:
        return [c for c in self.server.get_clients().values() if self.is_teacher(c.client_id)]

    # --- what the class sees ------------------------------------------------------------
    def _bounce(self, client_id: Any, message: Any) -> None:
        """Put a refused change back on the page that made it: its controls show the server's values."""
        if not isinstance(message, _messages.GuiUpdateMessage):
            return
        handle = self.server.gui._gui_input_handle_from_uuid.get(message.uuid)
        client = self.server.get_clients().get(client_id)
        if handle is None or client is None:
            return
        impl = handle._impl
        current = {k: getattr(impl, k) for k in message.updates if hasattr(impl, k)}
        client._websock_connection.queue_message(_messages.GuiUpdateMessage(message.uuid, current))

    def _on_connect(self, client: viser.ClientHandle) -> None:
        if self.is_teacher(client.client_id):
            client.add_notification(
                "Teacher", "you steer this run; the class watches", auto_close_seconds=6.0
            )
            return
        client.gui.add_markdown("**Class view**: the teacher steers the run; your camera is your own.")
        if self.lock_class_controls:
            for i, delay in enumerate(LOCK_DELAYS_S):
                timer = threading.Timer(delay, self.lock, (client,))
                timer.daemon = True
                timer.name = f"stviz-class-lock-{client.client_id}-{i}"
                timer.start()

    def lock(self, client: viser.ClientHandle) -> None:
        """Show ``client`` the controls and keyboard shortcuts disabled, the teacher's folders hidden."""
        if client.client_id not in self.server.get_clients():
            return
        gui = self.server.gui
        send = client._websock_connection.queue_message
        for uuid in list(gui._gui_input_handle_from_uuid):
            send(_messages.GuiUpdateMessage(uuid, {"disabled": True}))
        for uuid, handle in list(gui._container_handle_from_uuid.items()):
            if getattr(handle, "label", None) in TEACHER_FOLDERS:  # the root container has none
                send(_messages.GuiUpdateMessage(uuid, {"visible": False}))
        for uuid in list(gui._command_handle_from_uuid):  # the teacher's keys: no hotkey on this page
            send(_messages.CommandUpdateMessage(uuid, {"disabled": True}))

    def lock_all(self) -> None:
        """Lock every class page again (after the controls were rebuilt or re-enabled)."""
        if not self.lock_class_controls:
            return
        for client in self.server.get_clients().values():
            if not self.is_teacher(client.client_id):
                self.lock(client)


def _room_host(host: str) -> str:
    """The address to print for ``host``: for a wildcard bind, this machine's name on the network."""
    if host not in ("0.0.0.0", "::", ""):
        return f"[{host}]" if ":" in host else host
    import socket

    name = socket.gethostname()
    try:
        addrs = {a[4][0] for a in socket.getaddrinfo(name, None, socket.AF_INET)}
    except OSError:
        addrs = set()
    lan = sorted(a for a in addrs if not a.startswith("127."))
    return lan[0] if lan else name


def class_urls(host: str, port: int, token: str) -> tuple[str, str]:
    """The teacher's URL (with the token) and the class's."""
    base = f"http://{_room_host(host)}:{port}/"
    return f"{base}?token={token}", base


__all__ = ["TOKEN_BYTES", "Classroom", "class_urls"]
