"""Mocap bridge status onto the ground link: ``<topic_prefix>/<vehicle_id>/mocap``.

``aaal mocap-status --ground CONFIG`` runs this beside the bridges (on the companion
computer, as the vehicle account): every bridge status heard on Zenoh is published, QoS 0 and
not retained (a stale status must not greet a late operator), newest per bridge only, so an
outage never builds a backlog. Its MQTT client id is its own (``aaal-mocap-<vehicle_id>``):
the vehicle's :class:`~aaal_flight.ground.link.GroundLink` is never kicked off, and no last
will touches the vehicle's presence topic.
"""

from __future__ import annotations

import asyncio
import logging
import threading
from collections.abc import Mapping
from typing import Any

import aiomqtt

from aaal_flight.ground.config import GroundLinkConfig
from aaal_flight.ground.reconnect import Backoff, refused_for_good
from aaal_flight.ground.schema import SCHEMA_VERSION, encode, to_jsonable

log = logging.getLogger("aaal.ground.mocap")


def mocap_payload(vehicle: str, status: Mapping[str, Any]) -> dict[str, Any]:
    """One bridge's status (``mocap.bridges.status.to_dict``) as a ground-link message."""
    return {"v": SCHEMA_VERSION, "type": "mocap", "vehicle": vehicle,
            "status": to_jsonable(dict(status))}


class MocapUplink:
    """Newest status per bridge, sent by :meth:`run` (thread-safe :meth:`offer`)."""

    def __init__(self, cfg: GroundLinkConfig) -> None:
        self.cfg = cfg
        self._pending: dict[str, bytes] = {}
        self._lock = threading.Lock()
        self.sent = 0
        self.replaced = 0   # statuses superseded before they could be sent (link down/slow)
        self.connected = False

    def offer(self, status: Mapping[str, Any]) -> None:
        payload = encode(mocap_payload(self.cfg.vehicle_id, status))
        with self._lock:
            self.replaced += str(status.get("bridge")) in self._pending
            self._pending[str(status.get("bridge"))] = payload

    def _take(self) -> list[bytes]:
        with self._lock:
            out, self._pending = list(self._pending.values()), {}
        return out

    async def run(self) -> None:
        """Connect, send, reconnect with backoff; returns when cancelled or refused for good."""
        cfg = self.cfg
        password = cfg.password()
        backoff = Backoff(cfg.reconnect_min_s, cfg.reconnect_max_s)
        tls = aiomqtt.TLSParameters(ca_certs=cfg.tls.ca_file or None,
                                    certfile=cfg.tls.cert_file or None,
                                    keyfile=cfg.tls.key_file or None) if cfg.tls.enabled else None
        while True:
            try:
                async with aiomqtt.Client(
                        cfg.host, cfg.port, username=cfg.username or None, password=password,
                        identifier=f"aaal-mocap-{cfg.vehicle_id}", clean_session=True,
                        keepalive=cfg.keepalive_s, timeout=cfg.publish_timeout_s,
                        tls_params=tls, logger=log) as client:
                    self.connected = True
                    backoff.reset()
                    while True:
                        for payload in self._take():
                            await client.publish(cfg.topic("mocap"), payload, qos=0)
                            self.sent += 1
                        await asyncio.sleep(0.05)
            except aiomqtt.MqttError as exc:
                if refused_for_good(exc):
                    raise
                log.warning("mocap uplink down (%s); retrying", exc)
            finally:
                self.connected = False
            await asyncio.sleep(backoff.delay())
