"""Connection strings of a MAVLink link: ``parse_url`` -> `LinkSpec` (udpin/udpout/tcp/tcpin/serial).

Split out of `stviz.mavlink.link`, which re-exports every name here.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

from stviz.errors import UserError

__all__ = ["DEFAULT_BAUD", "DEFAULT_URL", "LinkError", "LinkSpec", "parse_url"]

DEFAULT_URL = "udpin:127.0.0.1:14550"
"""Where a ground station listens by default (PX4 and ArduPilot SITL send their GCS link here)."""

DEFAULT_BAUD = 57600
"""Telemetry radios (SiK) run at 57600; a Pixhawk's USB port ignores the baud (115200 is usual)."""

_SCHEMES = ("udpin", "udpout", "udp", "tcpin", "tcp", "serial")
_UINT16_MAX = 65535


class LinkError(UserError):
    """A link that cannot be opened or a bad connection string; one line naming the URL or device."""


# --- connection strings ---------------------------------------------------------------------------
@dataclass(frozen=True)
class LinkSpec:
    """A parsed connection string.

    ``kind`` is "udpin" (listen), "udpout" (send to), "tcp" (connect to), "tcpin" (listen) or
    "serial"; network kinds have ``host`` and ``port``, serial ones ``device`` and ``baud``.
    """

    kind: str
    url: str
    host: str | None = None
    port: int | None = None
    device: str | None = None
    baud: int | None = None

    @property
    def pymavlink_device(self) -> str:
        """The string handed to ``mavutil.mavlink_connection``."""
        if self.kind == "serial":
            return str(self.device)
        return f"{self.kind}:{self.host}:{self.port}"

    def describe(self) -> str:
        if self.kind == "serial":
            return f"serial {self.device} at {self.baud} baud"
        return f"{self.kind}:{self.host}:{self.port}"


_SERIAL_RE = re.compile(r"^(/[^\s,:]+|(?:\\\\\.\\)?COM\d+)(?:[,:](.*))?$", re.IGNORECASE)
_HOST_RE = re.compile(r"^[A-Za-z0-9._-]+$")


def _bad(url: str, why: str) -> LinkError:
    return LinkError(f"bad link {url!r}: {why}")


def _parse_port(url: str, text: str) -> int:
    if not text.isdigit():
        raise _bad(url, f"port {text!r} is not a number")
    port = int(text)
    if not 1 <= port <= 65535:
        raise _bad(url, f"port {port} out of range 1..65535")
    return port


def _parse_baud(url: str, value: Any) -> int:
    try:
        baud = int(str(value).strip())
    except ValueError:
        raise _bad(url, f"baud {value!r} is not a number") from None
    if not 50 <= baud <= 12_000_000:
        raise _bad(url, f"baud {baud} out of range 50..12000000")
    return baud


def parse_url(url: str | None = None, baud: int | None = None) -> LinkSpec:
    """Parse a pymavlink / MAVProxy connection string into a `LinkSpec`; LinkError if it is bad.

    ``udpin:HOST:PORT`` (listen), ``udpout:HOST:PORT`` (send to), ``udp:HOST:PORT`` (= udpin),
    ``tcp:HOST:PORT`` (connect to), ``tcpin:HOST:PORT`` (listen), or a serial device
    (``/dev/ttyACM0``, ``/dev/ttyUSB0``, ``COM3``; a ``,BAUD`` or ``:BAUD`` suffix is accepted, the
    ``baud`` argument wins, default 57600). MAVSDK's ``udpin://HOST:PORT`` spelling is accepted
    too. None or "" means `DEFAULT_URL`.
    """
    raw = DEFAULT_URL if url is None or not str(url).strip() else str(url).strip()
    text = raw
    if "\n" in text or "\r" in text:
        raise _bad(raw.splitlines()[0], "contains a line break")
    scheme, sep, rest = text.partition(":")
    scheme_l = scheme.lower()
    if sep and scheme_l in _SCHEMES:
        if rest.startswith("//"):
            rest = rest[2:]
        if scheme_l == "serial":
            return _parse_serial(raw, rest, baud)
        kind = "udpin" if scheme_l == "udp" else scheme_l
        host, sep2, port_text = rest.rpartition(":")
        if not sep2:
            raise _bad(raw, f"expected {kind}:HOST:PORT")
        if not host:
            raise _bad(raw, "missing host (e.g. 127.0.0.1)")
        if not _HOST_RE.match(host):
            raise _bad(raw, f"host {host!r} is not a host name or IPv4 address")
        port = _parse_port(raw, port_text)
        if kind in ("udpout", "tcp") and host == "0.0.0.0":
            raise _bad(raw, f"{kind} needs a destination host, not 0.0.0.0")
        return LinkSpec(kind=kind, url=raw, host=host, port=port)
    if _looks_serial(text):
        return _parse_serial(raw, text, baud)
    if sep and _HOST_RE.match(scheme) and rest.isdigit():  # MAVProxy's bare HOST:PORT is UDP in
        port = _parse_port(raw, rest)
        return LinkSpec(kind="udpin", url=raw, host=scheme, port=port)
    if text.lower().endswith((".tlog", ".bin", ".ulg")):
        raise _bad(raw, "this is a flight log, not a live link (replay it instead)")
    if sep and scheme and not scheme.startswith("/"):
        raise _bad(
            raw,
            f"unknown scheme {scheme + ':'!r} (expected udpin:, udpout:, udp:, tcp:, tcpin: "
            "or a serial device such as /dev/ttyACM0 or COM3)",
        )
    raise _bad(
        raw,
        "not a connection string (expected udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, "
        "tcpin:HOST:PORT or a serial device such as /dev/ttyACM0 or COM3)",
    )


def _looks_serial(text: str) -> bool:
    return _SERIAL_RE.match(text) is not None


def _parse_serial(raw: str, text: str, baud: int | None) -> LinkSpec:
    m = _SERIAL_RE.match(text)
    if m is None:
        raise _bad(raw, f"{text!r} is not a serial device (e.g. /dev/ttyACM0 or COM3)")
    device, suffix = m.group(1), m.group(2)
    if baud is not None:
        b = _parse_baud(raw, baud)
    elif suffix is not None:
        b = _parse_baud(raw, suffix)
    else:
        b = DEFAULT_BAUD
    return LinkSpec(kind="serial", url=raw, device=device, baud=b)
