"""The read-only gate of the MAVLink link: `check_outgoing` lets out only heartbeats, telemetry
requests (REQUEST_DATA_STREAM, SET_MESSAGE_INTERVAL, REQUEST_MESSAGE) and PARAM_REQUEST_LIST.

Split out of `stviz.mavlink.link`, which re-exports every name here.
"""

from __future__ import annotations

import os
from typing import Any

# pymavlink picks MAVLink 1 or 2 when it is first imported: ask for 2 before that happens.
os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil

__all__ = ["ReadOnlyError", "check_outgoing"]

_MAV_CMD_SET_MESSAGE_INTERVAL = 511
_MAV_CMD_REQUEST_MESSAGE = 512
_ALLOWED_COMMANDS = frozenset({_MAV_CMD_SET_MESSAGE_INTERVAL, _MAV_CMD_REQUEST_MESSAGE})
_ALLOWED_PLAIN = frozenset({"HEARTBEAT", "REQUEST_DATA_STREAM", "PARAM_REQUEST_LIST"})


class ReadOnlyError(RuntimeError):
    """An attempt to send something other than a heartbeat or a telemetry-rate request."""


# --- the read-only gate ---------------------------------------------------------------------------
def check_outgoing(msg: Any) -> None:
    """Raise ReadOnlyError unless ``msg`` is a HEARTBEAT, a REQUEST_DATA_STREAM, a PARAM_REQUEST_LIST
    (a read: the vehicle answers with PARAM_VALUE) or a COMMAND_LONG /
    COMMAND_INT whose command is MAV_CMD_SET_MESSAGE_INTERVAL or MAV_CMD_REQUEST_MESSAGE."""
    try:
        mtype = msg.get_type()
    except AttributeError:
        raise ReadOnlyError(f"refusing to send {type(msg).__name__}: not a MAVLink message") from None
    if mtype in _ALLOWED_PLAIN:
        return
    if mtype in ("COMMAND_LONG", "COMMAND_INT"):
        command = int(getattr(msg, "command", -1))
        if command in _ALLOWED_COMMANDS:
            return
        name = _enum_name("MAV_CMD", command, "MAV_CMD_")
        raise ReadOnlyError(
            f"refusing to send {mtype} {name} ({command}): the link is read-only "
            "(only SET_MESSAGE_INTERVAL and REQUEST_MESSAGE commands)"
        )
    raise ReadOnlyError(
        f"refusing to send {mtype}: the link is read-only "
        "(only HEARTBEAT, REQUEST_DATA_STREAM, PARAM_REQUEST_LIST and telemetry-rate commands)"
    )


def _mav() -> Any:
    """The current pymavlink dialect module (set_dialect can swap it)."""
    return mavutil.mavlink


def _enum_name(enum: str, value: int, prefix: str = "") -> str:
    entry = _mav().enums.get(enum, {}).get(int(value))
    if entry is None:
        return str(value)
    name = entry.name
    return name[len(prefix) :] if prefix and name.startswith(prefix) else name


def _ensure_mavlink2() -> None:
    """pymavlink imported elsewhere without MAVLINK20 speaks MAVLink 1: switch to 2 (as pymavlink
    itself does when it first hears a MAVLink 2 frame)."""
    if getattr(_mav(), "WIRE_PROTOCOL_VERSION", "2.0") != "2.0":
        os.environ["MAVLINK20"] = "1"
        mavutil.set_dialect(mavutil.current_dialect)
