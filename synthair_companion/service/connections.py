"""The links the service's configuration names, created (not started): one MAVLink link
per ``[mavlink] links`` URL and, with ``[outputs] msp_port``, the MSP output link. The
daemon wires them (router, mirroring, state notices) and starts and closes them.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from synthair_companion.links import Link, is_device_path, open_link
from synthair_companion.mavlink.signing import SigningConfig
from synthair_companion.settings.service import MavlinkSection, OutputsSection


def msp_link_url(port: str, baud: int) -> str:
    """The link URL of ``outputs.msp_port``: a serial device at ``baud``
    (``/dev/ttyS2`` -> ``serial:/dev/ttyS2:BAUD``), else the link URL it is
    (``tcp:HOST:PORT``, e.g. an ArduPilot SITL ``--serialN tcp:PORT``)."""
    text = port.strip()
    return f"serial:{text}:{baud}" if is_device_path(text) else text


def open_mavlink_links(m: MavlinkSection, clock: Callable[[], float],
                       signing: SigningConfig | None) -> list[Link]:
    """The MAVLink links, named ``link<i>:<url>``, all with the one signing policy; a
    UDP link forgets a silent peer after ``peer_timeout_s``."""
    links = []
    for i, url in enumerate(m.links):
        kwargs: dict[str, Any] = {"name": f"link{i}:{url}", "clock": clock,
                                  "signing": signing}
        if url.startswith(("udpin:", "udpout:")):
            kwargs["peer_timeout_s"] = m.peer_timeout_s
        links.append(open_link(url, **kwargs))
    return links


def open_msp_link(out: OutputsSection, clock: Callable[[], float]) -> Link | None:
    """The raw-bytes link MSP goes out on, or None without ``msp_port``."""
    if not out.msp_port:
        return None
    return open_link(msp_link_url(out.msp_port, out.msp_baud), name="msp", raw=True,
                     clock=clock)
