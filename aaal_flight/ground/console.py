"""The operator's end of the ground link: what ``aaal ground`` runs.

:class:`ConsoleCore` is pure (typed line → command payloads; received payload → display
lines) so it is tested without a terminal or a broker; :func:`run_console` joins it to MQTT
with any async source of lines and any sink of output lines, and reconnects when the broker
goes away (an operator who needs ``abort`` must not find the console dead after a blip).
"""

from __future__ import annotations

import asyncio
import json
import math
import random
import secrets
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass, field
from typing import Any

import aiomqtt

from aaal_flight.ground.config import GroundLinkConfig
from aaal_flight.ground.reconnect import Backoff, refused_for_good
from aaal_flight.ground.schema import SCHEMA_VERSION, CommandKind, command_payload, encode
from mocap.base.tasks import reap

ALIASES: dict[str, CommandKind] = {
    "start": CommandKind.START_LANDING, "start_landing": CommandKind.START_LANDING,
    "hold": CommandKind.HOLD, "abort": CommandKind.ABORT, "land": CommandKind.LAND,
    "disarm": CommandKind.DISARM, "kill": CommandKind.KILL,
}

HELP = ("commands: start | hold | abort | land | disarm | kill (then: confirm TOKEN) | "
        "help | quit")

LEAVES = ("telemetry", "event", "ack", "status", "mocap")

# A session must stay up this long (or reconnect_max_s, if longer) before the backoff starts
# again from reconnect_min_s: see Backoff.session_ended.
STABLE_SESSION_S = 5.0


def _vec(v: Any) -> str:
    if isinstance(v, list) and all(isinstance(x, int | float) for x in v):
        return "(" + ",".join(f"{x:+.2f}" for x in v) + ")"
    return "-" if v is None else str(v)


def _short(payload: bytes, limit: int = 80) -> str:
    """A payload as a short repr, for a ``! bad ... payload`` line."""
    return repr(payload[:limit]) + ("..." if len(payload) > limit else "")


@dataclass
class ConsoleCore:
    """State of one operator session: its nonce, the next sequence number, the vehicle's
    session (learnt from its status and acks: commands are addressed to it) and a pending kill
    token. A new console is a new session and counts from 1 (the vehicle bounds the jumps)."""

    first_seq: int = 1
    session: str = field(default_factory=lambda: secrets.token_hex(8))
    vehicle_session: str | None = None
    telemetry_every_s: float = 0.5  # display at most this often (telemetry comes at 10 Hz)
    as_json: bool = False
    quit: bool = False
    seq: int = field(init=False)
    kill_token: str | None = field(init=False, default=None)
    _last_shown_t: float = field(init=False, default=-math.inf)

    def __post_init__(self) -> None:
        self.seq = self.first_seq - 1

    def _next_seq(self) -> int:
        self.seq += 1
        return self.seq

    def handle_line(self, line: str, *, link_up: bool = True
                    ) -> tuple[list[dict[str, Any]], list[str]]:
        """One typed line → (command payloads to publish, lines to show).

        With ``link_up`` false a command is refused here, without spending a sequence number
        (see :func:`run_console` for why it is not queued); help and quit still work.
        """
        words = line.strip().split()
        if not words:
            return [], []
        word = words[0].lower()
        if word in ("quit", "exit"):
            self.quit = True
            return [], ["bye"]
        if word in ("help", "?"):
            return [], [HELP]
        if word == "confirm":
            if len(words) != 2:
                return [], ["usage: confirm TOKEN (the token printed with the kill request)"]
            if not link_up:
                return [], [self._not_sent("kill confirm")]
            return [self._command(CommandKind.KILL, words[1])], \
                [f"> kill confirm (seq {self.seq})"]
        kind = ALIASES.get(word)
        if kind is None or len(words) != 1:
            return [], [f"unknown command {line.strip()!r}; {HELP}"]
        if not link_up:
            return [], [self._not_sent(str(kind))]
        return [self._command(kind)], [f"> {kind} (seq {self.seq})"]

    def _command(self, kind: CommandKind, token: str | None = None) -> dict[str, Any]:
        return command_payload(self._next_seq(), kind, token, session=self.session,
                               to=self.vehicle_session)

    @staticmethod
    def _not_sent(what: str) -> str:
        return f"! {what} NOT SENT: link down; type it again once 'connected' is shown"

    def handle_message(self, leaf: str, payload: bytes) -> list[str]:
        """A payload received on ``<prefix>/<vehicle>/<leaf>`` → lines to show. Never raises.

        Whatever arrives (a vehicle on another schema, a bug, anything the broker lets
        through) is shown as one ``!`` line when it cannot be rendered: an exception here
        would end the console, and with it the operator's abort.
        """
        try:
            doc = json.loads(payload)
        except (ValueError, RecursionError):  # not JSON, not UTF-8, or nested past the stack
            return [f"! unreadable {leaf} payload ({len(payload)} bytes)"]
        try:
            return self._handle_doc(leaf, doc)
        except Exception:  # noqa: BLE001 -- any field of any type: see the docstring
            return [f"! bad {leaf} payload: {_short(payload)}"]

    def _handle_doc(self, leaf: str, doc: Any) -> list[str]:
        """:meth:`handle_message` once decoded; may raise on fields of the wrong type.

        State (telemetry thinning, kill token) is only updated once the line has been
        rendered, so a bad payload changes nothing.
        """
        if not isinstance(doc, dict) or doc.get("v") != SCHEMA_VERSION:
            return [f"! {leaf} payload of unknown version: {str(doc)[:60]}"]
        t = doc.get("t_s")
        if leaf == "telemetry":
            if not isinstance(t, int | float) or not math.isfinite(t):
                # An infinite t_s would hide all later telemetry (see below): refuse it.
                raise ValueError(f"telemetry t_s {t!r}")
            # Thinning: at most one line per telemetry_every_s of the vehicle's clock. A
            # t_s below the last shown one is a restarted vehicle, shown at once (its clock
            # starts again from 0; waiting for the old one to be passed would hide it).
            if self._last_shown_t <= t < self._last_shown_t + self.telemetry_every_s:
                return []
        line = (json.dumps({"topic": leaf, **doc}, separators=(",", ":")) if self.as_json
                else self._format(leaf, doc))
        if leaf == "telemetry":
            self._last_shown_t = t
        if leaf == "ack" and doc.get("status") == "confirm" and isinstance(doc.get("token"),
                                                                           str):
            self.kill_token = doc["token"]
        if leaf in ("ack", "status") and isinstance(doc.get("session"), str):
            new = doc["session"] != self.vehicle_session and self.vehicle_session is not None
            self.vehicle_session = doc["session"]
            if new:  # a restarted vehicle: earlier commands were meant for the one before
                line += f"\n* vehicle session is now {self.vehicle_session}"
        return [line]

    def _format(self, leaf: str, doc: dict[str, Any]) -> str:
        if leaf == "telemetry":
            s = doc.get("state") or {}
            link = doc.get("link") or {}
            return (f"[{doc.get('t_s', 0):9.2f}s] q={s.get('q', '-')} "
                    f"mode={s.get('px4_mode', '-')} armed={s.get('armed', '-')} "
                    f"bat={s.get('battery_v', '-')}V e_p={_vec(s.get('e_p_m'))} "
                    f"sup={s.get('supervisor_action', '-')} "
                    f"drop={link.get('telemetry_dropped', 0)}")
        if leaf == "event":
            return f"* [{doc.get('t_s', 0):9.2f}s] {doc.get('kind')}: {doc.get('text')}"
        if leaf == "ack":
            status = doc.get("status")
            head = f"< {doc.get('cmd')} (seq {doc.get('seq')}): {status}"
            if status == "confirm":
                return (f"{head}: KILL cuts the motors. Type 'confirm {doc.get('token')}' "
                        f"within {doc.get('expires_in_s', 0):.0f} s to confirm")
            if status == "refused":
                return f"{head}: {doc.get('reason')} ({doc.get('detail')})"
            return head
        if leaf == "status":
            return f"* vehicle {doc.get('vehicle')} {'online' if doc.get('online') else 'OFFLINE'}"
        if leaf == "mocap":  # one bridge's status (mocap/bridges/status.py), about 1 Hz
            st = doc["status"]
            bodies = "; ".join(f"{b['body']} {b['rate_hz']:.0f} Hz" for b in st["bodies"])
            bad = " ".join(f"{k} {v}" for k, v in sorted(st["counters"].items()) if v)
            return f"~ mocap {st['bridge']} {st['state']}: {bodies or 'no bodies'}" + (
                f"  [{bad}]" if bad else "")
        return f"? {leaf}: {doc}"


VEHICLE_STATUS_WAIT_S = 2.0  # at most this long after connecting, for the vehicle's status


class NeverConnectedError(Exception):
    """:func:`run_console` gave up: no connection within ``connect_timeout_s`` of its start."""

    def __init__(self, host: str, port: int, waited_s: float,
                 last_error: BaseException | None) -> None:
        self.host, self.port, self.waited_s, self.last_error = host, port, waited_s, last_error
        why = f" (last error: {_reason(last_error)})" if last_error is not None else ""
        super().__init__(f"no connection to broker {host}:{port} within {waited_s:g} s{why}")


@dataclass(eq=False)
class _Connection:
    """One live MQTT session: what typed commands are published on, and how it says it died.

    ``generation`` counts sessions (1 for the first). A command is bound to the session that
    was up when its line was read and is never published on a later one.
    """

    client: aiomqtt.Client
    generation: int
    up_at: float  # loop time of its CONNACK and subscriptions
    lost: asyncio.Event = field(default_factory=asyncio.Event)
    error: aiomqtt.MqttError | None = None
    inflight: set[asyncio.Task[None]] = field(default_factory=set)


def _client(cfg: GroundLinkConfig, password: str | None) -> aiomqtt.Client:
    # clean_session: nothing the broker held for an earlier session is worth showing late.
    return aiomqtt.Client(cfg.host, cfg.port, username=cfg.username or None,
                          password=password, clean_session=True,
                          keepalive=cfg.keepalive_s, timeout=cfg.publish_timeout_s,
                          tls_params=aiomqtt.TLSParameters(
                              ca_certs=cfg.tls.ca_file or None,
                              certfile=cfg.tls.cert_file or None,
                              keyfile=cfg.tls.key_file or None)
                          if cfg.tls.enabled else None)


async def run_console(cfg: GroundLinkConfig, core: ConsoleCore, lines: AsyncIterator[str],
                      out: Callable[[str], None], *, password: str | None = None,
                      linger_s: float = 1.0, rng: random.Random | None = None,
                      hold_lines_until_connected: bool = True,
                      connect_timeout_s: float | None = None,
                      stable_session_s: float | None = None) -> int:
    """Connect as the operator, show what arrives, send what is typed, until quit or EOF.

    A broker that is not up yet, or that drops us, is retried with the link's backoff
    (``reconnect_min_s`` .. ``reconnect_max_s``, see :class:`Backoff`), one ``!`` line per
    failure; ``core`` (sequence numbers, pending kill token) and ``lines`` carry over. The
    backoff starts again from ``reconnect_min_s`` only after a session that stayed up
    ``stable_session_s`` (default: :data:`STABLE_SESSION_S` or ``reconnect_max_s``, whichever
    is longer), so a broker that accepts then drops at once is not hammered.

    With ``hold_lines_until_connected`` (a script's piped commands: they wait for the broker,
    as they always did) nothing is read from ``lines`` before the first connection, and
    ``connect_timeout_s`` (None: no limit) bounds that wait with :class:`NeverConnectedError`.
    Without it (an operator at a terminal) lines are read at once: ``quit`` and EOF work
    before any connection, and a command typed before it is refused like one typed during an
    outage. From the first connection on, a command typed while the link is down
    is reported not sent and dropped, never queued: the operator chose it for the vehicle's
    state at that moment, and an ``abort``, ``land`` or ``confirm`` delivered after an outage
    of unknown length would act on a state nobody is looking at any more. Typing it again
    once ``connected`` is shown is a deliberate decision on the current state.

    Lines are read by a task of their own, never held up by a publish awaiting its PUBACK
    (aiomqtt does not fail one when the connection drops: it waits ``publish_timeout_s``,
    longer than a reconnect takes). Each command is published by its own task on the session
    that was up when its line was read; a publish still unacknowledged when that session ends
    is reported ``may not have been sent``, never repeated on the next session.

    Returns 0 after quit/EOF (once the commands already sent have their PUBACK or failed);
    raises :class:`aiomqtt.MqttError` when the broker refuses us (bad credentials, not
    authorised: see :func:`refused_for_good`), since retrying those cannot succeed, and
    :class:`NeverConnectedError` as above.
    """
    loop = asyncio.get_running_loop()
    deadline = None if connect_timeout_s is None else loop.time() + connect_timeout_s
    stable_s = (max(STABLE_SESSION_S, cfg.reconnect_max_s) if stable_session_s is None
                else stable_session_s)
    password = cfg.password() if password is None else password
    backoff = Backoff(cfg.reconnect_min_s, cfg.reconnect_max_s, rng or random.Random())
    current: _Connection | None = None  # the session up right now, if any
    generation = 0  # sessions so far
    first_connect = asyncio.Event()
    inflight: set[asyncio.Task[None]] = set()  # publishes of every session, for quit/EOF
    latest: _Connection | None = None  # the last session that connected

    async def publish(conn: _Connection, payload: dict[str, Any]) -> None:
        what = f"{payload['cmd']} (seq {payload['seq']})"
        if current is not conn:
            # Its session ended between reading the line and this task's first step: the
            # link was down by the time the command could leave. Same rule as a line typed
            # while down.
            out(f"! {what} NOT SENT: link lost before it left; type it again once "
                f"'connected' is shown")
            return
        try:
            await conn.client.publish(cfg.topic("cmd"), encode(payload), qos=1)
        except aiomqtt.MqttError as exc:
            # No PUBACK: the broker may or may not have it. Say so, and do not resend it on
            # the next session (same reason as for lines typed while down: it would be late).
            out(f"! {what} may not have been sent ({exc}); watch for its ack, type it again "
                f"if none comes")
            conn.error = exc
            conn.lost.set()  # a publish that timed out means a hung broker: reconnect
        except asyncio.CancelledError:
            # Its session ended (or the console did) before the PUBACK came.
            out(f"! {what} may not have been sent (link lost before the broker acknowledged "
                f"it); watch for its ack, type it again if none comes")
            raise

    def send(conn: _Connection, payload: dict[str, Any]) -> None:
        """Publish ``payload`` on ``conn`` in a task of its own (lines keep being read)."""
        task = asyncio.create_task(publish(conn, payload))
        for tasks in (inflight, conn.inflight):
            tasks.add(task)
            task.add_done_callback(tasks.discard)

    async def settle() -> None:
        """Wait for the commands already sent: each ends with its PUBACK, its timeout or its
        session, so this is bounded by ``publish_timeout_s``."""
        while inflight:
            await asyncio.wait(set(inflight))

    async def typed() -> None:
        if hold_lines_until_connected:
            await first_connect.wait()
        async for line in lines:
            conn = current  # the line is judged against the link as it is when it is read
            payloads, texts = core.handle_line(line, link_up=conn is not None)
            for text in texts:
                out(text)
            if conn is not None:  # handle_line gives no payloads while the link is down
                for payload in payloads:
                    send(conn, payload)
            if core.quit:
                await settle()
                return
        await settle()
        await asyncio.sleep(linger_s)  # input ended (a pipe): let the last acks arrive

    async def show(client: aiomqtt.Client) -> None:
        async for message in client.messages:
            leaf = str(message.topic).rsplit("/", 1)[-1]
            payload = message.payload if isinstance(message.payload, bytes) else b""
            for text in core.handle_message(leaf, payload):  # never raises
                out(text)
        raise aiomqtt.MqttError("message stream ended")

    async def session() -> None:
        """One connection, from connect to the MqttError that ends it (always raises)."""
        nonlocal current, generation, latest
        async with _client(cfg, password) as client:
            for leaf in LEAVES:
                await client.subscribe(cfg.topic(leaf), qos=1)
            generation += 1
            conn = _Connection(client, generation, loop.time())
            latest = conn
            shower = asyncio.create_task(show(client))
            lost = asyncio.create_task(conn.lost.wait())
            # Commands are addressed to the vehicle's session, from its retained status: give
            # it a moment to arrive (a vehicle never seen is told by its stale_session ack).
            t_wait = loop.time() + VEHICLE_STATUS_WAIT_S
            while core.vehicle_session is None and loop.time() < t_wait and not shower.done():
                await asyncio.sleep(0.01)
            current = conn
            # Only now: "connected" is the operator's cue that a typed command will be sent.
            # HELP once: a flapping link must not fill the screen with it.
            out(f"connected to {cfg.host}:{cfg.port} as {cfg.username}; vehicle "
                f"{cfg.vehicle_id}." + (f" {HELP}" if generation == 1 else ""))
            first_connect.set()
            try:
                await asyncio.wait((shower, lost), return_when=asyncio.FIRST_COMPLETED)
            finally:
                current = None  # from here on, typed commands are reported not sent
                # Its unacknowledged publishes end with it (reported), before "link lost".
                await _cancel(shower, lost, *conn.inflight)
            if shower.done() and not shower.cancelled():
                shower.result()  # the MqttError of the dropped connection
            raise conn.error or aiomqtt.MqttError("link lost")

    def budget() -> float | None:
        """Seconds left to make the first connection (None: no limit, or connected once)."""
        if deadline is None or generation > 0:
            return None
        return max(0.0, deadline - loop.time())

    last_error: BaseException | None = None
    reader = asyncio.create_task(typed())
    try:
        while True:
            generation_before = generation
            attempt = asyncio.create_task(session())
            while not (attempt.done() or reader.done()):
                left = budget()
                if left == 0.0:  # never connected, and out of time (a connect may hang)
                    await _cancel(attempt)
                    raise NeverConnectedError(cfg.host, cfg.port, connect_timeout_s or 0.0,
                                              last_error)
                await asyncio.wait((attempt, reader), timeout=left,
                                   return_when=asyncio.FIRST_COMPLETED)
            if reader.done():
                await _cancel(attempt)
                reader.result()
                return 0
            exc = attempt.exception()
            if not isinstance(exc, aiomqtt.MqttError):
                attempt.result()  # a bug, not the network: let it show
                raise RuntimeError("console session ended without an error")
            if refused_for_good(exc):
                raise exc
            last_error = exc
            if generation > generation_before and latest is not None:
                backoff.session_ended(loop.time() - latest.up_at, stable_s)
            delay = backoff.delay()
            if generation > generation_before:  # this attempt had connected: a live link died
                out(f"! link lost: {_reason(exc)}; reconnecting in {delay:.2g} s")
            else:
                out(f"! cannot connect to {cfg.host}:{cfg.port}: {_reason(exc)}; retrying in "
                    f"{delay:.2g} s")
            left = budget()
            await asyncio.wait((reader,), timeout=delay if left is None else min(delay, left))
            if reader.done():
                reader.result()
                return 0
    finally:
        await _cancel(reader, *inflight)


def _reason(exc: BaseException) -> str:
    """The error and what caused it: aiomqtt's "Disconnected during message iteration" alone
    does not tell the operator whether the broker went away or the network did."""
    cause = exc.__cause__
    return f"{exc} ({cause})" if cause is not None and str(cause) else str(exc)


async def _cancel(*tasks: asyncio.Task[Any]) -> None:
    """Cancel and reap tasks whose outcome no longer matters."""
    await reap(tasks)  # a task may swallow one cancel (asyncio.wait_for on 3.11)


async def stdin_lines() -> AsyncIterator[str]:
    """Lines typed on stdin (a terminal or a pipe), without blocking the event loop."""
    import sys

    loop = asyncio.get_running_loop()
    reader = asyncio.StreamReader()
    await loop.connect_read_pipe(lambda: asyncio.StreamReaderProtocol(reader), sys.stdin)
    while True:
        raw = await reader.readline()
        if not raw:
            return
        yield raw.decode(errors="replace")
