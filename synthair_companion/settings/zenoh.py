"""``[zenoh]`` section of the service configuration: session mode, endpoints, scouting,
keys and rates of the Zenoh republishing (design.md "Zenoh keys").

Defaults are loopback only: a peer listening on ``tcp/127.0.0.1:7447`` with multicast and
gossip scouting off, so nothing is exposed on a vehicle's network unless configured. TLS
and user/password authentication are passed through to zenoh for deployments that leave
the vehicle; anything else goes in ``extra_json5`` (merged last into the zenoh config).

This module never imports zenoh: :meth:`ZenohSection.zenoh_config` returns the plain
dict that :class:`synthair_companion.outputs.zenoh_pub.ZenohPublisher` hands to
``zenoh.Config.from_json5``.
"""

from __future__ import annotations

import copy
import re
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from synthair_companion.settings.limits import MAX_HEALTH_HZ, MAX_OUTPUT_HZ

#: Link protocols zenoh 1.x understands in an endpoint ``<proto>/<address>``.
PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws", "unixsock-stream", "unixpipe", "serial", "vsock")
#: Protocols whose address is ``host:port``.
HOST_PORT_PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws")
#: Characters that make a key expression a pattern or a selector, not one key.
_KEY_FORBIDDEN = re.compile(r"[*$?#\s]")
_HOST_PORT = re.compile(r"^(?P<host>\[[0-9A-Fa-f:.]+\]|[^\[\]:/]+):(?P<port>\d+)$")


def check_endpoint(ep: str) -> str:
    """Return ``ep`` stripped if it is a zenoh endpoint, else raise ValueError saying why.

    Accepted: ``<proto>/<address>[?<metadata>][#<config>]`` with a known protocol; for
    tcp/udp/tls/quic/ws the address is ``host:port`` (IPv6 in brackets), port 0-65535.
    """
    if not isinstance(ep, str) or not ep.strip():
        raise ValueError("empty endpoint")
    ep = ep.strip()
    proto, sep, rest = ep.partition("/")
    if not sep or not rest:
        raise ValueError(f"{ep!r} is not <protocol>/<address> (e.g. tcp/127.0.0.1:7447)")
    if proto not in PROTOCOLS:
        raise ValueError(f"{ep!r}: unknown protocol {proto!r} (one of {', '.join(PROTOCOLS)})")
    if proto in HOST_PORT_PROTOCOLS:
        addr = re.split(r"[?#]", rest, maxsplit=1)[0]
        m = _HOST_PORT.match(addr)
        if m is None:
            raise ValueError(f"{ep!r}: address must be host:port (IPv6 as [addr]:port)")
        port = int(m.group("port"))
        if not 0 <= port <= 65535:
            raise ValueError(f"{ep!r}: port {port} out of range 0-65535")
    return ep


def check_key(key: str, what: str = "key") -> str:
    """A concrete zenoh key expression: non-empty chunks, no wildcards or selectors."""
    if not key or key.startswith("/") or key.endswith("/") or "//" in key:
        raise ValueError(f"{what} {key!r}: must be non-empty chunks separated by '/'")
    if _KEY_FORBIDDEN.search(key):
        raise ValueError(f"{what} {key!r}: must not contain '*', '$', '?', '#' or spaces")
    return key


def _merge(dst: dict, src: dict) -> dict:
    for k, v in src.items():
        if isinstance(v, dict) and isinstance(dst.get(k), dict):
            _merge(dst[k], v)
        else:
            dst[k] = copy.deepcopy(v)
    return dst


class ZenohSection(BaseModel):
    """Zenoh republishing settings (``[zenoh]`` in the service config)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    #: ``false`` runs the service without zenoh (it need not even be installed).
    enabled: bool = True
    #: Session mode. ``client`` needs ``connect`` endpoints (a router) and ignores
    #: ``listen``; zenoh refuses to open a client whose router is not up yet, whereas a
    #: ``peer`` with ``connect`` endpoints opens anyway and keeps retrying (reconnects
    #: after a router restart), so prefer peer + connect for a service.
    mode: Literal["peer", "client", "router"] = "peer"
    #: Endpoints to listen on (loopback by default).
    listen: list[str] = Field(default_factory=lambda: ["tcp/127.0.0.1:7447"])
    #: Endpoints to connect to (a router, or other peers).
    connect: list[str] = Field(default_factory=list)
    #: UDP multicast scouting (discovers peers on the LAN; off: nothing is announced).
    multicast_scouting: bool = False
    #: Gossip scouting (learn peers through the sessions one is connected to). Two peers
    #: that only connect to a router need it (and a listen endpoint each): the router
    #: introduces them and they connect directly. Clients of a router do not.
    gossip_scouting: bool = False
    #: Key prefix; default ``synthair/<vehicle_id>``.
    prefix: str | None = None
    #: Airdata publication rate [Hz] on the log time base; None = every output step.
    airdata_hz: float | None = Field(default=None, gt=0, le=MAX_OUTPUT_HZ)
    #: Health publication rate [Hz] (the daemon's, or :class:`HealthTicker`'s).
    health_hz: float = Field(default=1.0, gt=0, le=MAX_HEALTH_HZ)
    #: Bound of each topic's send queue; when full the oldest sample is dropped (counted).
    queue_size: int = Field(default=64, ge=1, le=100_000)
    #: TLS (``tls/...`` endpoints): PEM files passed to ``transport.link.tls``.
    tls_root_ca_certificate: Path | None = None
    tls_connect_certificate: Path | None = None
    tls_connect_private_key: Path | None = None
    tls_listen_certificate: Path | None = None
    tls_listen_private_key: Path | None = None
    #: User/password authentication (``transport.auth.usrpwd``); the password is read
    #: from ``password_file`` (first line) when the session opens.
    username: str | None = None
    password_file: Path | None = None
    #: Anything else, merged last into the zenoh config (e.g. ``{"transport": {...}}``).
    extra_json5: dict[str, Any] | None = None

    @field_validator("listen", "connect")
    @classmethod
    def _endpoints(cls, v: list[str]) -> list[str]:
        out = []
        for i, ep in enumerate(v):
            try:
                out.append(check_endpoint(ep))
            except ValueError as exc:
                raise ValueError(f"endpoint {i}: {exc}") from None
        return out

    @field_validator("prefix")
    @classmethod
    def _prefix(cls, v: str | None) -> str | None:
        return None if v is None else check_key(v, "prefix")

    @model_validator(mode="after")
    def _consistent(self) -> ZenohSection:
        if self.mode == "client" and not self.connect and self.enabled:
            raise ValueError("connect: client mode needs at least one endpoint (a router)")
        if (self.username is None) != (self.password_file is None):
            raise ValueError("username and password_file must be set together")
        pairs = (("tls_connect_certificate", "tls_connect_private_key"),
                 ("tls_listen_certificate", "tls_listen_private_key"))
        for a, b in pairs:
            if (getattr(self, a) is None) != (getattr(self, b) is None):
                raise ValueError(f"{a} and {b} must be set together")
        return self

    # ------------------------------------------------------------------ derived
    def key_prefix(self, vehicle_id: str) -> str:
        """The effective key prefix (``prefix`` or ``synthair/<vehicle_id>``)."""
        if self.prefix is not None:
            return self.prefix
        return check_key(f"synthair/{check_key(str(vehicle_id), 'vehicle_id')}", "prefix")

    def zenoh_config(self) -> dict[str, Any]:
        """The zenoh 1.x configuration (JSON5-compatible dict) for these settings."""
        cfg: dict[str, Any] = {
            "mode": self.mode,
            "connect": {"endpoints": list(self.connect)},
            "listen": {"endpoints": [] if self.mode == "client" else list(self.listen)},
            "scouting": {
                "multicast": {"enabled": self.multicast_scouting},
                "gossip": {"enabled": self.gossip_scouting},
            },
        }
        tls = {
            "root_ca_certificate": self.tls_root_ca_certificate,
            "connect_certificate": self.tls_connect_certificate,
            "connect_private_key": self.tls_connect_private_key,
            "listen_certificate": self.tls_listen_certificate,
            "listen_private_key": self.tls_listen_private_key,
        }
        tls = {k: str(v) for k, v in tls.items() if v is not None}
        if self.tls_connect_certificate is not None:
            tls["enable_mtls"] = True
        if tls:
            cfg.setdefault("transport", {}).setdefault("link", {})["tls"] = tls
        if self.username is not None and self.password_file is not None:
            try:
                text = Path(self.password_file).read_text().splitlines()
            except OSError as exc:
                raise ValueError(f"zenoh.password_file: {self.password_file}: {exc}") from exc
            password = text[0] if text else ""
            cfg.setdefault("transport", {})["auth"] = {
                "usrpwd": {"user": self.username, "password": password}
            }
        if self.extra_json5:
            _merge(cfg, self.extra_json5)
        return cfg
