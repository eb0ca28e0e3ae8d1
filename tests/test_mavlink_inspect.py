"""The live inspector's data on a real loopback link: stviz's own published vehicle answers the
parameter request the link sends only when asked; any field of any message is kept to plot."""

from __future__ import annotations

import math

import numpy as np
import pytest

from stviz.mavlink.inspect import MessageLog, numeric_fields
from stviz.mavlink.link import MavlinkLink, ReadOnlyError, check_outgoing
from stviz.mavlink.publisher import SimPublisher
from tests.test_mavlink_link import free_udp_port, wait_until
from tests.test_mavlink_publisher import Flight

pytestmark = pytest.mark.timeout(120)


def test_parameters_on_request_and_fields_of_the_published_vehicle() -> None:
    port = free_udp_port()
    link = MavlinkLink(f"udpin:127.0.0.1:{port}").start()
    pub = SimPublisher(f"udpout:127.0.0.1:{port}")
    try:
        with Flight(pub) as flight:
            assert link.wait_for_vehicle(15.0)
            assert wait_until(lambda: len(link.message_series("ATTITUDE", "roll")[0]) > 20, 15.0)
            # nothing asked yet: no PARAM_VALUE heard
            assert link.parameters() == ({}, None)
            assert "PARAM_VALUE" not in link.state().message_counts
            link.request_parameters()
            assert wait_until(lambda: link.parameters()[0] != {}, 10.0)
            values, count = link.parameters()
            assert values == {"STVIZ_SIM": 1.0} and count == 1  # the publisher's one parameter
            assert link.state().sent_counts.get("PARAM_REQUEST_LIST") == 1
            # ATTITUDE.yaw as received is the published simulation's yaw (NED, rad) at that time_boot_ms
            t, boot = link.message_series("ATTITUDE", "time_boot_ms")
            _, yaw = link.message_series("ATTITUDE", "yaw")
            assert len(t) == len(yaw) > 20 and np.all(np.diff(t) >= 0)
            assert {"roll", "pitch", "yaw", "rollspeed", "time_boot_ms"} <= set(
                link.message_fields("ATTITUDE")
            )
            ms = int(boot[-1])
            x = flight.states.get(ms)
            if x is not None:  # published at this exact step: compare (ENU yaw -> NED yaw = pi/2 - yaw)
                w, qx, qy, qz = x[6:10]
                yaw_enu = math.atan2(2 * (w * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
                d = (math.pi / 2 - yaw_enu) - yaw[-1]
                assert abs(math.remainder(d, 2 * math.pi)) < 1e-3
    finally:
        link.stop()
        pub.close()


def test_parameter_request_is_the_only_new_message_the_gate_lets_out() -> None:
    from pymavlink.dialects.v20 import ardupilotmega as m

    check_outgoing(m.MAVLink_param_request_list_message(1, 1))
    for msg in (
        m.MAVLink_param_set_message(1, 1, b"ARMING_CHECK", 0.0, 9),
        m.MAVLink_param_request_read_message(1, 1, b"ARMING_CHECK", -1),  # harmless, but not needed
    ):
        with pytest.raises(ReadOnlyError):
            check_outgoing(msg)


def test_message_log_keeps_the_last_messages_per_type() -> None:
    from pymavlink.dialects.v20 import ardupilotmega as m

    log = MessageLog(keep=5)
    for i in range(8):
        log.add(100.0 + i, m.MAVLink_attitude_message(i * 10, 0.1 * i, 0, 0, 0, 0, 0))
    log.add(200.0, m.MAVLink_statustext_message(6, b"hello"))
    t, v = log.series("ATTITUDE", "roll")
    np.testing.assert_allclose(t, 100.0 + np.arange(3, 8))
    np.testing.assert_allclose(v, 0.1 * np.arange(3, 8))
    assert log.types() == ["ATTITUDE", "STATUSTEXT"]
    assert numeric_fields(m.MAVLink_statustext_message(6, b"hello")) == ["severity", "id", "chunk_seq"]
    assert log.series("ATTITUDE", "nope")[0].size == 0 and log.series("NOPE", "x")[0].size == 0
