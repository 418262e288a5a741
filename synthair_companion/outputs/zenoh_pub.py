"""Zenoh republishing of the estimate, fault events and health (issue 6).

Keys (design.md): ``<prefix>/airdata``, ``<prefix>/events``, ``<prefix>/health``, a
queryable ``<prefix>/state`` answering the latest estimate and health, and a liveliness
token ``<prefix>/alive`` while the publisher is started.

Publishing never stalls the caller: ``publish_*`` only appends to a bounded per-topic
queue (when full the oldest sample is dropped and counted) and wakes a background
thread, which serialises the payload (pydantic -> JSON, ``application/json``) and does
the zenoh put with congestion control DROP, so a slow or absent subscriber costs the
pipeline nothing. :meth:`ZenohPublisher.stats` counts what was published, dropped and
answered; it is added to every health payload as ``zenoh``.

zenoh is imported only by :meth:`ZenohPublisher.start`: this module imports without
eclipse-zenoh installed (``zenoh.enabled = false`` runs without it).
"""

from __future__ import annotations

import json
import logging
import queue
import threading
import time
from collections import deque
from collections.abc import Callable
from typing import Any

from pydantic import BaseModel

from synthair_companion.outputs.payloads import (
    AirdataPayload,
    EventPayload,
    HealthPayload,
    StatePayload,
    ZenohStats,
)
from synthair_companion.settings.zenoh import ZenohSection

log = logging.getLogger(__name__)

#: Topics in the order the background thread serves them (events first).
TOPICS = ("events", "health", "airdata")
_MODELS: dict[str, type[BaseModel]] = {
    "airdata": AirdataPayload, "events": EventPayload, "health": HealthPayload,
}
#: How long close() lets the background thread flush what is queued [s].
CLOSE_FLUSH_S = 1.0
#: Tolerance of the airdata decimation grid, as a fraction of the period.
_DECIMATE_TOL = 1e-3

Payload = dict[str, Any] | BaseModel


class ZenohUnavailable(RuntimeError):
    """eclipse-zenoh is not installed, or the session could not be opened."""


def _import_zenoh():
    try:
        import zenoh
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ZenohUnavailable(
            "eclipse-zenoh is not installed (pip install 'eclipse-zenoh>=1.10,<2'), "
            "or set zenoh.enabled = false"
        ) from exc
    return zenoh


class ZenohPublisher:
    """Publishes the service's state on Zenoh; see the module docstring.

    ``publish_airdata``/``publish_event``/``publish_health`` take a payload model or a
    dict of its fields (``vehicle_id`` and ``version`` are filled in when missing) and
    return at once; they are safe to call from any one thread (the pipeline's).
    """

    def __init__(self, cfg: ZenohSection, vehicle_id: str):
        self.cfg = cfg
        self.vehicle_id = str(vehicle_id)
        self.prefix = cfg.key_prefix(self.vehicle_id)
        self.keys = {t: f"{self.prefix}/{t}" for t in (*TOPICS, "state", "alive")}
        self._queues: dict[str, deque] = {t: deque() for t in TOPICS}
        self._lock = threading.Lock()
        # wake-up of the idle background thread: a SimpleQueue token (one C lock
        # release for the caller, cheaper than threading.Event.set), sent only when the
        # thread says it is idle
        self._wake: queue.SimpleQueue = queue.SimpleQueue()
        self._idle = False
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._zenoh = None
        self._session = None
        self._publishers: dict[str, Any] = {}
        self._queryable = None
        self._token = None
        self._encoding = None
        # latest payloads for the queryable (references only: serialised on a query)
        self._latest_airdata: Payload | None = None
        self._latest_health: Payload | None = None
        self._state: dict[str, Any] = {}
        # counters
        self._published = dict.fromkeys(TOPICS, 0)
        self._dropped = dict.fromkeys(TOPICS, 0)
        self._decimated = 0
        self._queries = 0
        self._errors = 0
        self._period = 1.0 / cfg.airdata_hz if cfg.airdata_hz else None
        self._next_airdata_t: float | None = None

    # ------------------------------------------------------------------ lifecycle
    @property
    def started(self) -> bool:
        return self._session is not None

    def start(self) -> None:
        """Open the session and declare the publishers, the queryable and the token.

        A no-op when ``cfg.enabled`` is false. Raises :class:`ZenohUnavailable` when
        zenoh is missing or the session cannot be opened (e.g. the port is in use).
        """
        if not self.cfg.enabled or self.started:
            return
        zenoh = _import_zenoh()
        self._zenoh = zenoh
        try:
            conf = zenoh.Config.from_json5(json.dumps(self.cfg.zenoh_config()))
            session = zenoh.open(conf)
        except Exception as exc:
            zc = self.cfg.zenoh_config()
            eps = ", ".join([f"listen {e}" for e in zc["listen"]["endpoints"]]
                            + [f"connect {e}" for e in zc["connect"]["endpoints"]])
            raise ZenohUnavailable(
                f"zenoh session ({self.cfg.mode}, {eps or 'no endpoints'}): {exc}") from exc
        self._encoding = zenoh.Encoding.APPLICATION_JSON
        drop = zenoh.CongestionControl.DROP
        prio = {"events": zenoh.Priority.DATA_HIGH, "health": zenoh.Priority.DATA_LOW,
                "airdata": zenoh.Priority.DATA}
        try:
            for t in TOPICS:
                self._publishers[t] = session.declare_publisher(
                    self.keys[t], encoding=self._encoding, congestion_control=drop,
                    priority=prio[t], reliability=zenoh.Reliability.RELIABLE,
                )
            self._queryable = session.declare_queryable(self.keys["state"], self._on_query)
            self._token = session.liveliness().declare_token(self.keys["alive"])
        except Exception as exc:
            self._publishers = {}
            session.close()
            raise ZenohUnavailable(f"zenoh declarations under {self.prefix!r}: {exc}") from exc
        self._session = session
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="zenoh-pub", daemon=True)
        self._thread.start()
        log.info("zenoh: %s session %s, prefix %s", self.cfg.mode, session.zid(), self.prefix)

    def close(self) -> None:
        """Flush (bounded), undeclare everything (the token disappears), close the session."""
        if not self.started:
            return
        self._stop.set()
        self._wake.put(None)
        if self._thread is not None:
            self._thread.join(CLOSE_FLUSH_S + 1.0)
            self._thread = None
        for ent in (self._token, self._queryable, *self._publishers.values()):
            try:
                ent.undeclare()
            except Exception as exc:  # already gone with the session: harmless
                log.debug("zenoh undeclare: %s", exc)
        self._token = self._queryable = None
        self._publishers = {}
        try:
            self._session.close()
        finally:
            self._session = None

    def __enter__(self) -> ZenohPublisher:
        self.start()
        return self

    def __exit__(self, *_exc) -> None:
        self.close()

    # ------------------------------------------------------------------ caller side
    def publish_airdata(self, payload: Payload) -> bool:
        """Queue one estimate; False if skipped by ``airdata_hz`` (log time base)."""
        self._latest_airdata = payload
        if self._period is not None:
            t = payload.t_s if isinstance(payload, BaseModel) else payload["t_s"]
            nxt = self._next_airdata_t
            if nxt is not None and t < nxt - _DECIMATE_TOL * self._period:
                self._decimated += 1
                return False
            # stay on the grid (average rate = airdata_hz) unless the stream jumped
            if nxt is None or t - nxt >= self._period or t < nxt - self._period:
                nxt = t
            self._next_airdata_t = nxt + self._period
        self._enqueue("airdata", payload)
        return True

    def publish_event(self, event: Payload) -> None:
        """Queue one fault transition."""
        self._enqueue("events", event)

    def publish_health(self, health: Payload) -> None:
        """Queue one health report (``zenoh`` stats and ``t_s`` are filled in)."""
        self._latest_health = health
        self._enqueue("health", health)

    def set_state(self, state: dict[str, Any]) -> None:
        """What the queryable answers, merged over the latest published airdata/health.

        Keys are those of :class:`StatePayload` (``airdata``, ``health``, ``t_s``);
        values may be models or dicts.
        """
        self._state = dict(state)

    def _enqueue(self, topic: str, payload: Payload) -> None:
        if not self.started:
            return
        q = self._queues[topic]
        with self._lock:
            if len(q) >= self.cfg.queue_size:
                q.popleft()
                self._dropped[topic] += 1
            q.append(payload)
        if self._idle:
            self._idle = False
            self._wake.put(None)

    def matching(self, topic: str) -> bool:
        """Whether some subscriber currently matches ``<prefix>/<topic>`` (False if not
        started). Declarations take 100-200 ms to propagate after a subscriber appears."""
        pub = self._publishers.get(topic)
        return bool(pub is not None and pub.matching_status.matching)

    def stats(self) -> dict[str, Any]:
        """Counts: published and dropped per topic, decimated, queries answered, errors."""
        return {
            "published": dict(self._published),
            "dropped": dict(self._dropped),
            "decimated": self._decimated,
            "queries_answered": self._queries,
            "errors": self._errors,
        }

    # ------------------------------------------------------------------ serialisation
    def _complete(self, payload: Payload, model: type[BaseModel]) -> BaseModel:
        if isinstance(payload, BaseModel):
            if isinstance(payload, HealthPayload) and payload.zenoh is None:
                return payload.model_copy(update={"zenoh": ZenohStats(**self.stats())})
            return payload
        data = dict(payload)
        data.setdefault("vehicle_id", self.vehicle_id)
        if model is HealthPayload:
            data.setdefault("t_s", time.time())
            data.setdefault("zenoh", self.stats())
        return model.model_validate(data)

    def _encode(self, topic: str, payload: Payload) -> bytes:
        return self._complete(payload, _MODELS[topic]).model_dump_json().encode()

    def state_payload(self) -> StatePayload:
        """The queryable's answer now."""
        st = self._state
        air = st.get("airdata", self._latest_airdata)
        hea = st.get("health", self._latest_health)
        return StatePayload(
            vehicle_id=self.vehicle_id,
            t_s=st.get("t_s", time.time()),
            airdata=None if air is None else self._complete(air, AirdataPayload),
            health=None if hea is None else self._complete(hea, HealthPayload),
        )

    # ------------------------------------------------------------------ zenoh threads
    def _on_query(self, query) -> None:
        try:
            body = self.state_payload().model_dump_json().encode()
            query.reply(self.keys["state"], body, encoding=self._encoding)
            self._queries += 1
        except Exception as exc:
            self._errors += 1
            log.warning("zenoh state query: %s", exc)
            try:
                query.reply_err(str(exc).encode())
            except Exception:  # the querier may be gone
                pass

    def _pop(self) -> tuple[str, Payload] | None:
        with self._lock:
            for t in TOPICS:
                q = self._queues[t]
                if q:
                    return t, q.popleft()
        return None

    def _run(self) -> None:
        deadline = None
        while True:
            item = self._pop()
            if item is None:
                if self._stop.is_set():
                    return
                self._idle = True
                item = self._pop()  # appended before the caller saw _idle
                if item is None:
                    try:
                        self._wake.get(timeout=0.5)
                    except queue.Empty:
                        pass
                    self._idle = False
                    continue
                self._idle = False
            if self._stop.is_set():
                deadline = deadline or time.monotonic() + CLOSE_FLUSH_S
                if time.monotonic() > deadline:
                    return
            topic, payload = item
            try:
                self._publishers[topic].put(self._encode(topic, payload))
                self._published[topic] += 1
            except Exception as exc:
                self._errors += 1
                if self._errors <= 10 or self._errors % 1000 == 0:
                    log.warning("zenoh put %s (%d errors): %s", topic, self._errors, exc)


class HealthTicker:
    """Calls ``health_fn()`` every ``1/hz`` seconds (wall clock) on a thread and publishes
    what it returns with :meth:`ZenohPublisher.publish_health` (None: skip)."""

    def __init__(self, publisher: ZenohPublisher, health_fn: Callable[[], Payload | None],
                 hz: float | None = None):
        self.publisher = publisher
        self.health_fn = health_fn
        self.period = 1.0 / (hz if hz else publisher.cfg.health_hz)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.ticks = 0

    def start(self) -> HealthTicker:
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="zenoh-health", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
            self._thread = None

    def _run(self) -> None:
        nxt = time.monotonic()
        while not self._stop.is_set():
            try:
                h = self.health_fn()
                if h is not None:
                    self.publisher.publish_health(h)
                    self.ticks += 1
            except Exception as exc:
                log.warning("health: %s", exc)
            nxt += self.period
            now = time.monotonic()
            if nxt < now:  # fell behind (suspended): resynchronise, don't burst
                nxt = now + self.period
            self._stop.wait(nxt - now)
