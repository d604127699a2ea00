"""The vehicle's end of the ground link: one asyncio task between bounded queues and MQTT.

The control loop never waits for the network: ``publish_telemetry``/``publish_event`` are
plain functions that encode the payload and append it to a bounded deque (the oldest entry is
dropped when full, and counted), and ``take_commands`` drains accepted commands without
blocking. ``run()`` is the only coroutine that touches the broker; it reconnects with
exponential backoff (with jitter, so a fleet does not reconnect in lockstep) and keeps running
whatever the broker does, until it is cancelled.

Call every method from the thread of the event loop that runs ``run()``.
"""

from __future__ import annotations

import asyncio
import dataclasses
import logging
import random
import secrets
import time
from collections import deque
from collections.abc import AsyncIterator, Callable, Mapping
from dataclasses import dataclass
from typing import Any

import aiomqtt

from aaal_flight.ground.config import GroundLinkConfig
from aaal_flight.ground.reconnect import Backoff
from aaal_flight.ground.schema import (
    AckStatus,
    Reason,
    ack_payload,
    encode,
    event_payload,
    status_payload,
    telemetry_payload,
)
from aaal_flight.ground.validator import CommandValidator, GroundCommand, Verdict
from mocap.base.tasks import reap

log = logging.getLogger("aaal.ground")


@dataclass
class LinkStats:
    """Counters of the link; copied into every telemetry sample under ``link``."""

    connected: bool = False
    connects: int = 0
    connect_failures: int = 0
    telemetry_sent: int = 0
    telemetry_dropped: int = 0
    events_sent: int = 0
    events_dropped: int = 0
    commands_accepted: int = 0
    commands_refused: int = 0
    encode_errors: int = 0  # publish_* calls with data JSON cannot hold (a bug in the caller)
    last_error: str = ""


def _default_token() -> str:
    return secrets.token_hex(4)


class GroundLink:
    """Telemetry, events and acks out; operator commands in. See docs/ground-link.md."""

    def __init__(self, cfg: GroundLinkConfig, *, clock: Callable[[], float] = time.monotonic,
                 token_source: Callable[[], str] = _default_token,
                 rng: random.Random | None = None) -> None:
        self.cfg = cfg
        self._clock = clock
        self._rng = rng or random.Random()
        # This process's session: commands must be addressed to it (``to``), so nothing
        # captured before a restart is accepted after it. The MQTT client id is unique per
        # process and secret (never published, unlike the session): a login that knows
        # another client's id can take it over and kick it off the broker (MQTT takeover).
        self.session = secrets.token_hex(8)
        self.client_id = f"aaal-vehicle-{cfg.vehicle_id}-{secrets.token_hex(8)}"
        self.validator = CommandValidator(token_source, vehicle_session=self.session,
                                          kill_confirm_timeout_s=cfg.kill_confirm_timeout_s,
                                          max_bytes=cfg.max_command_bytes,
                                          max_seq_jump=cfg.max_seq_jump)
        self.stats = LinkStats()
        self._telemetry: deque[bytes] = deque(maxlen=cfg.telemetry_queue_len)
        # Events and acks share one QoS-1 outbox so they leave in the order they happened.
        self._outbox: deque[tuple[str, bytes]] = deque(maxlen=cfg.event_queue_len)
        self._commands: asyncio.Queue[GroundCommand] = asyncio.Queue(cfg.command_queue_len)
        self._wake = asyncio.Event()
        self._period_s = 1.0 / cfg.telemetry_rate_hz
        self._next_telemetry_t = -float("inf")
        self._n_telemetry = 0
        self._n_event = 0

    # ----- the control loop's side: never awaits ------------------------------------------

    @property
    def connected(self) -> bool:
        return self.stats.connected

    def publish_telemetry(self, state: Mapping[str, Any], t_s: float | None = None) -> bool:
        """Queue one telemetry sample taken at app time ``t_s`` (default: now).

        Calls faster than ``telemetry_rate_hz`` are skipped (returns False), so the control
        loop may call this every step. The state is encoded now: later changes to the caller's
        arrays do not leak into the sample.
        """
        t = self._clock() if t_s is None else t_s
        if t < self._next_telemetry_t - 1e-6:
            return False
        # Keep the schedule (no drift from a loop that ticks a little late), unless we fell
        # a whole period behind (first call, or a pause): then restart it from now.
        late = t - self._next_telemetry_t >= self._period_s
        try:
            payload = encode(telemetry_payload(self.cfg.vehicle_id, self._n_telemetry + 1, t,
                                               state, dataclasses.asdict(self.stats)))
        except (TypeError, ValueError) as exc:
            self._encode_failed("telemetry", exc)
            return False
        self._next_telemetry_t = (t if late else self._next_telemetry_t) + self._period_s
        self._n_telemetry += 1
        if len(self._telemetry) == self._telemetry.maxlen:
            self.stats.telemetry_dropped += 1
        self._telemetry.append(payload)
        self._wake.set()
        return True

    def publish_event(self, kind: str, text: str, data: Mapping[str, Any] | None = None,
                      t_s: float | None = None) -> None:
        """Queue one event (mode change, abort, landing, ...) for QoS-1 delivery."""
        t = self._clock() if t_s is None else t_s
        try:
            payload = encode(event_payload(self.cfg.vehicle_id, self._n_event + 1, t, kind,
                                           text, data))
        except (TypeError, ValueError) as exc:
            self._encode_failed("event", exc)
            return
        self._n_event += 1
        self._queue_out(self.cfg.topic("event"), payload)

    def _encode_failed(self, what: str, exc: Exception) -> None:
        # The control loop must not die of a telemetry field; say it once, count every time.
        if self.stats.encode_errors == 0:
            log.error("%s not sent: %s", what, exc)
        self.stats.encode_errors += 1

    def take_commands(self) -> list[GroundCommand]:
        """Every accepted command not taken yet, oldest first; never blocks."""
        out = []
        while not self._commands.empty():
            out.append(self._commands.get_nowait())
        return out

    async def commands(self) -> AsyncIterator[GroundCommand]:
        """Accepted commands as they arrive (for an app task that waits on them)."""
        while True:
            yield await self._commands.get()

    # ----- the link task ----------------------------------------------------------------

    async def run(self) -> None:
        """Connect, serve, reconnect with backoff; returns only when cancelled."""
        password = self.cfg.password()  # a missing password file is a config error: raise
        backoff = Backoff(self.cfg.reconnect_min_s, self.cfg.reconnect_max_s, self._rng)
        while True:
            try:
                async with self._client(password) as client:
                    self.stats.connected = True
                    self.stats.connects += 1
                    backoff.reset()
                    log.info("ground link connected to %s:%d", self.cfg.host, self.cfg.port)
                    await client.subscribe(self.cfg.topic("cmd"), qos=1)
                    await client.publish(self.cfg.topic("status"),
                                         encode(status_payload(self.cfg.vehicle_id, True,
                                                               self.session)),
                                         qos=1, retain=True)
                    await self._serve(client)
            except aiomqtt.MqttError as exc:
                self.stats.last_error = str(exc)[:200]
                if not self.stats.connected:
                    self.stats.connect_failures += 1
                log.warning("ground link down (%s); retrying in ~%.1f s", exc, backoff.step_s)
            except Exception as exc:  # a bug here must not end the link for the whole flight
                self.stats.last_error = f"{type(exc).__name__}: {exc}"[:200]
                log.exception("ground link failed; restarting it")
            finally:
                self.stats.connected = False
            await asyncio.sleep(backoff.delay())

    def _client(self, password: str | None) -> aiomqtt.Client:
        cfg = self.cfg
        tls_params = None
        if cfg.tls.enabled:
            tls_params = aiomqtt.TLSParameters(ca_certs=cfg.tls.ca_file or None,
                                               certfile=cfg.tls.cert_file or None,
                                               keyfile=cfg.tls.key_file or None)
        will = aiomqtt.Will(cfg.topic("status"),
                            encode(status_payload(cfg.vehicle_id, False, self.session)),
                            qos=1, retain=True)
        # clean_session: commands queued by the broker while we were away must not be
        # delivered late; the operator sees from the acks what got through.
        return aiomqtt.Client(cfg.host, cfg.port, username=cfg.username or None,
                              password=password, identifier=self.client_id,
                              clean_session=True, keepalive=cfg.keepalive_s,
                              timeout=cfg.publish_timeout_s, will=will, tls_params=tls_params,
                              tls_insecure=cfg.tls.insecure_skip_hostname_check
                              if cfg.tls.enabled else None,
                              logger=log)

    async def _serve(self, client: aiomqtt.Client) -> None:
        tasks = [asyncio.create_task(self._send(client)),
                 asyncio.create_task(self._receive(client))]
        try:
            done, _ = await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
            for task in done:
                task.result()  # re-raise the MqttError that ended it
        finally:
            await reap(tasks)  # not cancel + await: a publish can swallow the cancel (3.11)

    async def _send(self, client: aiomqtt.Client) -> None:
        while True:
            if self._outbox:
                topic, payload = self._outbox.popleft()
                try:
                    await client.publish(topic, payload, qos=1)
                except BaseException:
                    # Put it back for the next connection, unless newer ones filled the room.
                    if len(self._outbox) < (self._outbox.maxlen or 0):
                        self._outbox.appendleft((topic, payload))
                    raise
                self.stats.events_sent += 1
            elif self._telemetry:
                await client.publish(self.cfg.topic("telemetry"), self._telemetry.popleft(),
                                     qos=0)
                self.stats.telemetry_sent += 1
            else:
                self._wake.clear()
                await self._wake.wait()

    async def _receive(self, client: aiomqtt.Client) -> None:
        async for message in client.messages:
            payload = message.payload
            if not isinstance(payload, bytes | bytearray):
                payload = str(payload).encode() if payload is not None else b""
            self.handle_command_payload(bytes(payload), retained=bool(message.retain))

    def handle_command_payload(self, payload: bytes, *, retained: bool = False) -> Verdict:
        """Judge one command payload, hand it to the app if accepted, queue the ack."""
        t = self._clock()
        verdict = self.validator.check(payload, t, retained=retained)
        command = verdict.command
        if command is not None:
            try:
                self._commands.put_nowait(command)
            except asyncio.QueueFull:
                verdict = dataclasses.replace(verdict, status=AckStatus.REFUSED,
                                              reason=Reason.BUSY)
        if verdict.accepted:
            self.stats.commands_accepted += 1
            log.info("command %s (seq %s) accepted", verdict.kind, verdict.seq)
        elif verdict.status is AckStatus.REFUSED:
            self.stats.commands_refused += 1
            log.warning("command refused: %s %s (seq %s, %d bytes)", verdict.reason.code,
                        verdict.detail, verdict.seq, len(payload))
            self.publish_event("command_refused", verdict.reason.message,
                               {"reason": verdict.reason.code, "seq": verdict.seq,
                                "detail": verdict.detail}, t_s=t)
        expires_in = None if verdict.expires_t_s is None else verdict.expires_t_s - t
        ack = ack_payload(self.cfg.vehicle_id, t, verdict.status, verdict.reason,
                          detail=verdict.detail, seq=verdict.seq, cmd=verdict.kind,
                          token=verdict.token, expires_in_s=expires_in, session=self.session)
        self._queue_out(self.cfg.topic("ack"), encode(ack))
        return verdict

    def _queue_out(self, topic: str, payload: bytes) -> None:
        if len(self._outbox) == self._outbox.maxlen:
            self.stats.events_dropped += 1
        self._outbox.append((topic, payload))
        self._wake.set()
