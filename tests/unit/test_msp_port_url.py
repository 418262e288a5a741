"""``outputs.msp_port``: a serial device (at ``msp_baud``) or a link URL (an ArduPilot SITL
serial port is a TCP server: ``tcp:127.0.0.1:5772``)."""

from __future__ import annotations

import pytest

from synthair_companion.links import TcpClientLink, parse_link_url
from synthair_companion.service.connections import msp_link_url
from synthair_companion.service.daemon import Daemon
from synthair_companion.settings.profile import load_profile
from synthair_companion.settings.service import ServiceConfig


@pytest.mark.parametrize(
    ("port", "url"),
    [
        ("/dev/ttyS2", "serial:/dev/ttyS2:57600"),
        (" /dev/serial/by-id/usb-FTDI-if00 ", "serial:/dev/serial/by-id/usb-FTDI-if00:57600"),
        ("COM3", "serial:COM3:57600"),
        ("serial:/dev/ttyUSB0:921600", "serial:/dev/ttyUSB0:921600"),
        ("tcp:127.0.0.1:5772", "tcp:127.0.0.1:5772"),
        ("TCP://localhost:5772", "TCP://localhost:5772"),
        ("udpout:10.0.0.2:14600", "udpout:10.0.0.2:14600"),
        ("tcpin:0.0.0.0:5800", "tcpin:0.0.0.0:5800"),
    ],
)
def test_msp_port_is_a_device_or_a_url(port, url):
    assert msp_link_url(port, 57600) == url
    parse_link_url(msp_link_url(port, 57600))  # every result is a valid link URL


def test_parsed_msp_urls():
    assert parse_link_url(msp_link_url("/dev/ttyS2", 57600)).baud == 57600
    tcp = parse_link_url(msp_link_url("tcp:127.0.0.1:5772", 57600))
    assert (tcp.kind, tcp.address) == ("tcp", ("127.0.0.1", 5772))


def test_daemon_opens_a_tcp_msp_link():
    cfg = ServiceConfig.model_validate({
        "mavlink": {"links": ["udpin:127.0.0.1:0"]}, "zenoh": {"enabled": False},
        "outputs": {"msp_port": "tcp:127.0.0.1:5772"},
    })
    d = Daemon(load_profile("kinematic"), cfg)
    assert isinstance(d.msp, TcpClientLink)
    assert d.msp.raw_mode
