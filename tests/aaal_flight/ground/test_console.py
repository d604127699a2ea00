"""The operator console: its pure core, and the real thing against a live link and broker."""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import json
import os
import pty
import random
import signal
import sys
from collections.abc import AsyncIterator

import aiomqtt
import pytest
from hypothesis import given
from hypothesis import strategies as st

from aaal_flight.ground.console import LEAVES, ConsoleCore, run_console
from aaal_flight.ground.link import GroundLink
from aaal_flight.ground.reconnect import Backoff, refused_for_good
from aaal_flight.ground.schema import CommandKind, encode, status_payload

from .conftest import PASSWORDS, Broker
from .test_link_broker import running, until


def test_that_typed_words_become_commands_with_increasing_seq() -> None:
    core = ConsoleCore(first_seq=41)
    sent = [core.handle_line(w)[0] for w in ("start", "hold", "abort", "land", "disarm", "kill")]
    assert [(p[0]["seq"], p[0]["cmd"]) for p in sent] == [
        (41, "start_landing"), (42, "hold"), (43, "abort"), (44, "land"), (45, "disarm"),
        (46, "kill")]
    assert all("token" not in p[0] for p in sent)


def test_that_confirm_sends_kill_with_the_token_and_bad_input_sends_nothing() -> None:
    core = ConsoleCore(first_seq=1, session="0b" * 8)
    payloads, _ = core.handle_line("confirm c0ffee")
    assert payloads == [{"v": 1, "type": "command", "seq": 1, "cmd": "kill",
                         "token": "c0ffee", "session": "0b" * 8, "to": None}]
    for line in ("", "fly", "hold now", "confirm", "KILL me"):
        assert core.handle_line(line)[0] == [], line
    assert core.seq == 1
    assert core.handle_line("quit") == ([], ["bye"]) and core.quit


def test_that_commands_go_to_the_vehicle_session_last_seen_and_a_restart_is_told() -> None:
    core = ConsoleCore()
    other = ConsoleCore()
    assert core.session != other.session  # each console is its own session
    core.handle_message("status", encode({"v": 1, "type": "status", "vehicle": "f",
                                          "online": True, "session": "aa" * 8}))
    assert core.handle_line("hold")[0][0]["to"] == "aa" * 8
    lines = core.handle_message("status", encode({"v": 1, "type": "status", "vehicle": "f",
                                                  "online": True, "session": "bb" * 8}))
    assert "session is now" in lines[-1]
    assert core.handle_line("land")[0][0]["to"] == "bb" * 8


def test_that_messages_render_and_telemetry_is_thinned() -> None:
    core = ConsoleCore(telemetry_every_s=0.5)
    tel = [encode({"v": 1, "type": "telemetry", "t_s": 0.1 * i, "state": {"q": 1},
                   "link": {}}) for i in range(10)]
    shown = [line for p in tel for line in core.handle_message("telemetry", p)]
    assert len(shown) == 2 and "q=1" in shown[0]
    ack = encode({"v": 1, "type": "ack", "seq": 3, "cmd": "kill", "status": "confirm",
                  "token": "beef", "expires_in_s": 10.0})
    (line,) = core.handle_message("ack", ack)
    assert "confirm beef" in line and core.kill_token == "beef"
    assert "OFFLINE" in core.handle_message("status", encode(status_payload("v1", False)))[0]
    assert core.handle_message("event", b"not json")[0].startswith("!")


BAD_PAYLOADS = [  # (leaf, doc): fields of the wrong type, each of which used to raise
    ("event", {"v": 1, "type": "event", "t_s": None, "kind": "x", "text": "y"}),
    ("event", {"v": 1, "type": "event", "t_s": "12", "kind": "x"}),
    ("ack", {"v": 1, "type": "ack", "seq": 1, "cmd": "kill", "status": "confirm",
             "token": "beef", "expires_in_s": None}),
    ("ack", {"v": 1, "type": "ack", "seq": 1, "cmd": "kill", "status": "confirm",
             "token": "beef", "expires_in_s": "soon"}),
    ("telemetry", {"v": 1, "type": "telemetry", "t_s": "1.5", "state": {}}),
    ("telemetry", {"v": 1, "type": "telemetry", "t_s": None, "state": {}}),
    ("telemetry", {"v": 1, "type": "telemetry", "t_s": float("inf"), "state": {}}),
    ("telemetry", {"v": 1, "type": "telemetry", "t_s": 1.0, "state": [1, 2]}),
    ("telemetry", {"v": 1, "type": "telemetry", "t_s": 1.0, "state": "flying"}),
    ("telemetry", {"v": 1, "type": "telemetry", "t_s": 1.0, "state": {}, "link": [0]}),
]


@pytest.mark.parametrize(("leaf", "doc"), BAD_PAYLOADS)
def test_that_a_malformed_payload_is_shown_as_bad_and_changes_nothing(
        leaf: str, doc: dict[str, object]) -> None:
    core = ConsoleCore(telemetry_every_s=10.0)
    (line,) = core.handle_message(leaf, json.dumps(doc).encode())
    assert line.startswith(f"! bad {leaf} payload: b'{{")
    assert core.kill_token is None  # the token of an ack that could not be shown is not kept
    # Nor did a bad telemetry sample use up the thinning window: the next good one shows.
    good = encode({"v": 1, "type": "telemetry", "t_s": 1.0, "state": {"q": 3}, "link": {}})
    assert "q=3" in core.handle_message("telemetry", good)[0]


def test_that_a_huge_or_deeply_nested_payload_is_one_short_line() -> None:
    core = ConsoleCore()
    assert core.handle_message("event", b"[" * 100_000)[0].startswith("! unreadable event")
    (line,) = core.handle_message("event", json.dumps(
        {"v": 1, "t_s": None, "text": "x" * 10_000}).encode())
    assert line.startswith("! bad event payload: ") and len(line) < 200


JSON = st.recursive(st.none() | st.booleans() | st.integers() | st.floats() | st.text(),
                    lambda children: st.lists(children, max_size=3)
                    | st.dictionaries(st.text(max_size=5), children, max_size=3), max_leaves=8)
FIELDS = st.sampled_from(["t_s", "state", "link", "kind", "text", "status", "seq", "cmd",
                          "token", "expires_in_s", "reason", "detail", "vehicle", "online"])


@given(leaf=st.sampled_from([*LEAVES, "other"]), as_json=st.booleans(),
       doc=st.dictionaries(FIELDS, JSON, max_size=8), raw=st.binary(max_size=40))
def test_that_handle_message_never_raises(leaf: str, as_json: bool, doc: dict[str, object],
                                          raw: bytes) -> None:
    core = ConsoleCore(as_json=as_json)
    for payload in (json.dumps({"v": 1, **doc}).encode(), raw):
        lines = core.handle_message(leaf, payload)
        assert all(isinstance(line, str) for line in lines) and len(lines) <= 1


def test_that_telemetry_from_a_restarted_vehicle_shows_at_once() -> None:
    core = ConsoleCore(telemetry_every_s=1.0)

    def shown(t_s: float) -> bool:
        return bool(core.handle_message("telemetry", encode(
            {"v": 1, "type": "telemetry", "t_s": t_s, "state": {}, "link": {}})))

    assert [shown(t) for t in (500.0, 500.5, 501.0)] == [True, False, True]
    assert [shown(t) for t in (0.0, 0.5, 1.0)] == [True, False, True]  # clock back to 0


async def test_that_the_console_commands_a_live_link_and_confirms_a_kill(broker: Broker) -> None:
    link = GroundLink(broker.link_config())
    core = ConsoleCore(first_seq=1000, telemetry_every_s=0.0)
    shown: list[str] = []

    async def typed() -> AsyncIterator[str]:
        yield "hold\n"
        yield "kill\n"
        await until(lambda: core.kill_token is not None)
        yield f"confirm {core.kill_token}\n"
        await until(lambda: any("seq 1002): accepted" in s for s in shown))
        link.publish_telemetry({"q": 2, "px4_mode": "LAND"}, t_s=5.0)
        await until(lambda: any("mode=LAND" in s for s in shown))
        yield "quit\n"

    async with running(link):
        await until(lambda: link.connected)
        rc = await asyncio.wait_for(run_console(broker.link_config("operator"), core, typed(),
                                                shown.append), 10)
    assert rc == 0
    assert [(c.seq, c.kind) for c in link.take_commands()] == [
        (1000, CommandKind.HOLD), (1002, CommandKind.KILL)]
    assert any("hold (seq 1000): accepted" in s for s in shown)


async def test_that_aaal_ground_runs_from_a_pipe_and_prints_json(broker: Broker) -> None:
    link = GroundLink(broker.link_config())
    pw = broker.link_config("operator").password_file
    async with running(link):
        await until(lambda: link.connected)
        proc = await asyncio.create_subprocess_exec(
            sys.executable, "-m", "aaal_flight", "ground", "--port", str(broker.port),
            "--vehicle-id", "test1", "--password-file", pw, "--seq-start", "7", "--json",
            "--linger-s", "1.5", stdin=asyncio.subprocess.PIPE, stdout=asyncio.subprocess.PIPE,
            stderr=asyncio.subprocess.PIPE)
        out, err = await asyncio.wait_for(proc.communicate(b"land\n"), 20)
    assert proc.returncode == 0, err.decode()
    docs = [json.loads(line) for line in out.decode().splitlines() if line.startswith("{")]
    acks = [d for d in docs if d["topic"] == "ack"]
    assert [(a["seq"], a["cmd"], a["status"]) for a in acks] == [(7, "land", "accepted")]
    assert [c.kind for c in link.take_commands()] == [CommandKind.LAND]


# ----- reconnecting ------------------------------------------------------------------------

WAIT_S = 30.0  # generous: waiting for an event, not a timing requirement (shared machines)


class Typist:
    """An operator at the keyboard: lines are typed when the test says so, from one iterator."""

    def __init__(self) -> None:
        self._q: asyncio.Queue[str | None] = asyncio.Queue()

    def type(self, line: str | None) -> None:
        """Type ``line``; None closes the input (EOF)."""
        self._q.put_nowait(line)

    async def lines(self) -> AsyncIterator[str]:
        while (line := await self._q.get()) is not None:
            yield line + "\n"


class Screen(list[str]):
    """What the console printed, with a way to wait for it."""

    def seen(self, text: str) -> int:
        return sum(text in line for line in self)

    async def shows(self, text: str, times: int = 1) -> None:
        await until(lambda: self.seen(text) >= times, WAIT_S)


@contextlib.asynccontextmanager
async def console(broker: Broker, core: ConsoleCore, typist: Typist, screen: Screen,
                  **kw: object) -> AsyncIterator[asyncio.Task[int]]:
    """``run_console`` as a task; ``publish_timeout_s`` goes to the config, the rest to it."""
    cfg = broker.link_config("operator", **{k: kw.pop(k) for k in ("publish_timeout_s",)
                                            if k in kw})
    task = asyncio.create_task(run_console(cfg, core, typist.lines(), screen.append,
                                           linger_s=0.0, **kw))  # type: ignore[arg-type]
    try:
        yield task
    finally:
        if not task.done():
            typist.type("quit")
            with contextlib.suppress(Exception):
                await asyncio.wait_for(asyncio.shield(task), WAIT_S)
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError, aiomqtt.MqttError):
            await task


async def test_that_the_console_reconnects_after_a_broker_restart_and_commands_again(
        broker: Broker) -> None:
    link = GroundLink(broker.link_config())
    core = ConsoleCore(first_seq=500, telemetry_every_s=0.0)
    typist, screen = Typist(), Screen()
    async with running(link), console(broker, core, typist, screen) as task:
        await screen.shows("connected to")
        await screen.shows("vehicle test1 online")
        typist.type("land")
        await screen.shows("land (seq 500): accepted")

        broker.stop(kill=True)  # a crash: no goodbye to either client
        await screen.shows("! link lost:")
        assert not task.done()
        online = screen.seen("vehicle test1 online")
        broker.start()  # same port, same accounts, no persistence: no retained status left
        await screen.shows("connected to", times=2)
        # The vehicle is back (and subscribed) once its fresh online status reaches us.
        await screen.shows("vehicle test1 online", times=online + 1)
        typist.type("hold")  # same core: the numbers go on from before the outage
        await screen.shows("hold (seq 501): accepted")
        typist.type("quit")
        rc = await asyncio.wait_for(task, WAIT_S)
    assert rc == 0
    assert [(c.seq, c.kind) for c in link.take_commands()] == [
        (500, CommandKind.LAND), (501, CommandKind.HOLD)]
    lost = [line for line in screen if line.startswith("! link lost:")]
    assert len(lost) == 1 and "reconnecting in" in lost[0]


async def test_that_a_line_typed_while_the_link_is_down_is_reported_not_sent_and_never_sent(
        broker: Broker) -> None:
    link = GroundLink(broker.link_config())
    core = ConsoleCore(first_seq=700, telemetry_every_s=0.0)
    typist, screen = Typist(), Screen()
    async with running(link), console(broker, core, typist, screen) as task:
        await screen.shows("connected to")
        await screen.shows("vehicle test1 online")
        broker.stop(kill=True)
        await screen.shows("! link lost:")
        typist.type("abort")
        typist.type("help")  # what needs no link still works
        await screen.shows("abort NOT SENT: link down")
        await screen.shows("commands: start")
        assert core.seq == 699  # no number spent on a command that did not leave

        broker.start()
        await screen.shows("connected to", times=2)
        await screen.shows("vehicle test1 online", times=2)
        typist.type("disarm")
        await screen.shows("disarm (seq 700): accepted")
        typist.type(None)  # EOF ends it like quit
        rc = await asyncio.wait_for(task, WAIT_S)
    assert rc == 0
    # The abort typed during the outage did not arrive late.
    assert [(c.seq, c.kind) for c in link.take_commands()] == [(700, CommandKind.DISARM)]


def test_that_confirm_while_down_is_not_sent_and_keeps_the_token() -> None:
    core = ConsoleCore(first_seq=1)
    core.kill_token = "beef"
    assert core.handle_line("confirm beef", link_up=False) == (
        [], ["! kill confirm NOT SENT: link down; type it again once 'connected' is shown"])
    assert core.handle_line("kill", link_up=False)[0] == []
    assert core.seq == 0 and core.kill_token == "beef"
    assert core.handle_line("quit", link_up=False) == ([], ["bye"])


async def test_that_the_console_waits_for_a_broker_that_is_not_up_yet(broker: Broker) -> None:
    broker.stop()
    link = GroundLink(broker.link_config())
    core = ConsoleCore(first_seq=900, telemetry_every_s=0.0)
    typist, screen = Typist(), Screen()
    typist.type("hold")  # typed before any connection: read once connected
    async with console(broker, core, typist, screen) as task:
        await screen.shows("! cannot connect to")
        assert not task.done() and core.seq == 899
        async with running(link):
            broker.start()
            await screen.shows("connected to")
            await screen.shows("hold (seq 900)")
            typist.type("quit")
            assert await asyncio.wait_for(task, WAIT_S) == 0
    assert "link lost" not in " ".join(screen)


async def test_that_a_wrong_password_ends_the_console_instead_of_retrying(
        broker: Broker) -> None:
    typist, screen = Typist(), Screen()
    with pytest.raises(aiomqtt.MqttError) as refused:
        await asyncio.wait_for(run_console(broker.link_config("operator"), ConsoleCore(),
                                           typist.lines(), screen.append,
                                           password="not-the-password"), WAIT_S)
    assert refused_for_good(refused.value)
    assert not any(line.startswith("!") for line in screen)  # no retry was announced

    bad = broker.dir / "bad.password"
    bad.write_text("not-the-password\n")
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "aaal_flight", "ground", "--port", str(broker.port),
        "--vehicle-id", "test1", "--password-file", str(bad), stdin=asyncio.subprocess.PIPE,
        stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE)
    out, err = await asyncio.wait_for(proc.communicate(b"hold\n"), WAIT_S)
    assert proc.returncode == 1, (out, err)
    assert "refused the connection" in err.decode() and "Not authorized" in err.decode()
    assert "--password-file" in err.decode()


async def test_that_malformed_payloads_through_the_broker_leave_the_console_commanding(
        broker: Broker) -> None:
    link = GroundLink(broker.link_config())
    core = ConsoleCore(first_seq=300, telemetry_every_s=0.0)
    typist, screen = Typist(), Screen()
    async with running(link), console(broker, core, typist, screen) as task, \
            aiomqtt.Client(broker.host, broker.port, username="vehicle",
                           password=PASSWORDS["vehicle"]) as impostor:
        await screen.shows("vehicle test1 online")
        for leaf, doc in BAD_PAYLOADS:  # as the vehicle account may publish them
            await impostor.publish(f"aaal/test1/{leaf}", json.dumps(doc), qos=1)
        await screen.shows("! bad ", times=len(BAD_PAYLOADS))
        assert not task.done()
        typist.type("abort")  # the console still commands
        await screen.shows("abort (seq 300): accepted")
        typist.type("quit")
        assert await asyncio.wait_for(task, WAIT_S) == 0
    assert [(c.seq, c.kind) for c in link.take_commands()] == [(300, CommandKind.ABORT)]


async def test_that_a_line_typed_in_an_outage_is_not_sent_late_behind_a_hung_publish(
        broker: Broker) -> None:
    """``land`` is published to a hung broker (SIGSTOP, no PUBACK), the broker dies, ``abort``
    is typed while ``! link lost`` is on the screen, the broker comes back. aiomqtt keeps the
    pending publish until ``publish_timeout_s`` (long here), so a console that read lines only
    between publishes would read ``abort`` then, find the new session up, and send it late."""
    link = GroundLink(broker.link_config())
    core = ConsoleCore(first_seq=800, telemetry_every_s=0.0)
    typist, screen = Typist(), Screen()
    async with running(link), console(broker, core, typist, screen,
                                      publish_timeout_s=WAIT_S / 2) as task:
        await screen.shows("vehicle test1 online")
        assert broker.proc is not None
        os.kill(broker.proc.pid, signal.SIGSTOP)  # hung: takes the PUBLISH, never answers
        try:
            typist.type("land")
            await screen.shows("> land (seq 800)")
            typist.type("help")  # to be read while the land publish is still pending
            await asyncio.sleep(0.3)  # let the PUBLISH reach the hung broker's socket
        finally:
            broker.stop(kill=True)  # SIGKILL works on a stopped process
        await screen.shows("! link lost:")
        typist.type("abort")
        broker.start()  # at once: the new session is up within 0.2 s
        await screen.shows("abort NOT SENT: link down")
        await screen.shows("connected to", times=2)
        await screen.shows("vehicle test1 online", times=2)
        typist.type("hold")  # anything a console held back would go out before it
        await screen.shows("hold (seq 801): accepted")
        # The land's session ended without its PUBACK: reported, and never sent again.
        await screen.shows("land (seq 800) may not have been sent")
        typist.type("quit")
        assert await asyncio.wait_for(task, WAIT_S) == 0
    kinds = [c.kind for c in link.take_commands()]
    assert CommandKind.ABORT not in kinds and kinds[-1:] == [CommandKind.HOLD]
    assert not any("abort (seq" in line for line in screen)
    # help was read while land was pending, not once the link was already lost.
    helps = [i for i, line in enumerate(screen) if line.startswith("commands:")]
    lost = next(i for i, line in enumerate(screen) if line.startswith("! link lost:"))
    assert helps and helps[0] < lost


# ----- before the first connection ---------------------------------------------------------

async def test_that_at_a_terminal_a_line_before_the_first_connection_is_not_sent(
        broker: Broker) -> None:
    broker.stop()
    link = GroundLink(broker.link_config())
    core = ConsoleCore(first_seq=100, telemetry_every_s=0.0)
    typist, screen = Typist(), Screen()
    async with console(broker, core, typist, screen, hold_lines_until_connected=False) as task:
        await screen.shows("! cannot connect to")
        typist.type("hold")  # the broker is not up yet: answered now, never sent later
        await screen.shows("hold NOT SENT: link down")
        assert core.seq == 99
        async with running(link):
            broker.start()
            await screen.shows("connected to")
            await screen.shows("vehicle test1 online")
            typist.type("disarm")
            await screen.shows("disarm (seq 100): accepted")
            typist.type("quit")
            assert await asyncio.wait_for(task, WAIT_S) == 0
    assert [(c.seq, c.kind) for c in link.take_commands()] == [(100, CommandKind.DISARM)]


async def test_that_at_a_terminal_quit_and_eof_work_before_any_connection(
        broker: Broker) -> None:
    broker.stop()
    for last in ("quit", None):
        typist, screen = Typist(), Screen()
        async with console(broker, ConsoleCore(), typist, screen,
                           hold_lines_until_connected=False) as task:
            await screen.shows("! cannot connect to")
            typist.type(last)
            assert await asyncio.wait_for(task, WAIT_S) == 0
        assert "connected to" not in " ".join(screen)


async def test_that_a_piped_console_that_never_connects_exits_1_naming_the_broker(
        broker: Broker) -> None:
    broker.stop()  # nothing listens on its port
    pw = broker.link_config("operator").password_file
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "aaal_flight", "ground", "--port", str(broker.port),
        "--vehicle-id", "test1", "--password-file", pw, "--connect-timeout-s", "1",
        stdin=asyncio.subprocess.PIPE, stdout=asyncio.subprocess.PIPE,
        stderr=asyncio.subprocess.PIPE)
    out, err = await asyncio.wait_for(proc.communicate(b"hold\n"), WAIT_S)
    assert proc.returncode == 1, (out, err)
    assert f"no connection to broker 127.0.0.1:{broker.port} within 1 s" in err.decode()
    assert "hold" not in out.decode()  # held, never read: neither sent nor refused


async def test_that_aaal_ground_at_a_terminal_refuses_early_lines_and_quits_unconnected(
        broker: Broker) -> None:
    broker.stop()
    pw = broker.link_config("operator").password_file
    leader, follower = pty.openpty()  # stdin is a terminal: the CLI must not hold lines
    try:
        proc = await asyncio.create_subprocess_exec(
            sys.executable, "-m", "aaal_flight", "ground", "--port", str(broker.port),
            "--vehicle-id", "test1", "--password-file", pw, "--connect-timeout-s", "1",
            stdin=follower, stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE)
        os.write(leader, b"hold\n")
        assert proc.stdout is not None
        seen = b""
        while b"NOT SENT" not in seen:
            seen += await asyncio.wait_for(proc.stdout.readline(), WAIT_S)
        await asyncio.sleep(1.5)  # past --connect-timeout-s, which must not apply here
        os.write(leader, b"quit\n")
        out, err = await asyncio.wait_for(proc.communicate(), WAIT_S)
    finally:
        os.close(leader)
        os.close(follower)
    # quit worked unconnected, and --connect-timeout-s does not apply at a terminal.
    assert proc.returncode == 0, (seen, out, err)
    assert b"hold NOT SENT: link down" in seen and b"bye" in out


# ----- a broker that accepts then drops at once --------------------------------------------

def test_that_the_backoff_restarts_only_after_a_session_that_stayed_up() -> None:
    backoff = Backoff(0.1, 1.0, random.Random(1))
    for _ in range(5):
        backoff.delay()
    assert backoff.step_s == 1.0
    backoff.session_ended(up_s=0.2, stable_s=5.0)  # accepted then dropped: no fresh start
    assert backoff.step_s == 1.0
    backoff.session_ended(up_s=5.0, stable_s=5.0)
    assert backoff.step_s == 0.1


# What mosquitto answers a fresh MQTT 3.1.1 session of the console with: CONNACK (4 bytes),
# then one SUBACK (5 bytes) per leaf. Cut there, the session is up and drops at once.
CONNACK_AND_SUBACKS = 4 + 5 * len(LEAVES)


@contextlib.asynccontextmanager
async def flapping_proxy(broker: Broker, cut_after: int) -> AsyncIterator[int]:
    """A TCP proxy to ``broker`` that closes each connection once ``cut_after`` bytes have
    come back from the broker; yields its port."""

    async def relay(client_r: asyncio.StreamReader, client_w: asyncio.StreamWriter) -> None:
        try:
            broker_r, broker_w = await asyncio.open_connection(broker.host, broker.port)
        except OSError:
            client_w.close()
            return

        async def upstream() -> None:
            while data := await client_r.read(4096):
                broker_w.write(data)
                await broker_w.drain()

        up = asyncio.create_task(upstream())
        try:
            sent = 0
            while sent < cut_after and (data := await broker_r.read(cut_after - sent)):
                client_w.write(data)
                await client_w.drain()
                sent += len(data)
        except OSError:
            pass
        finally:
            up.cancel()
            with contextlib.suppress(asyncio.CancelledError, OSError):
                await up
            for w in (client_w, broker_w):
                w.close()

    server = await asyncio.start_server(relay, broker.host, 0)
    try:
        yield server.sockets[0].getsockname()[1]
    finally:
        server.close()
        await server.wait_closed()


@pytest.mark.parametrize("stable_session_s", [None, 0.0])
async def test_that_a_broker_dropping_each_session_at_once_is_retried_ever_slower(
        broker: Broker, stable_session_s: float | None) -> None:
    """reconnect_min_s 0.05 doubling to reconnect_max_s 0.5: from the 5th loss on the step
    is 0.5 and each wait at least 0.25 s, unless every session counts as stable (0.0), in
    which case the wait stays at most reconnect_min_s."""
    screen = Screen()
    typist = Typist()
    async with flapping_proxy(broker, CONNACK_AND_SUBACKS) as port:
        cfg = dataclasses.replace(broker.link_config("operator"), port=port)
        task = asyncio.create_task(run_console(cfg, ConsoleCore(), typist.lines(),
                                               screen.append, linger_s=0.0,
                                               stable_session_s=stable_session_s))
        try:
            await screen.shows("! link lost:", times=7)
        finally:
            typist.type("quit")
            assert await asyncio.wait_for(task, WAIT_S) == 0
    waits = [float(line.rsplit("reconnecting in ", 1)[1].split()[0])
             for line in screen if line.startswith("! link lost:")]
    if stable_session_s is None:
        assert all(w >= 0.25 for w in waits[4:]), waits
    else:
        assert all(w <= 0.05 for w in waits), waits
    connected = [line for line in screen if line.startswith("connected to")]
    assert len(connected) >= 7 and "commands:" in connected[0]
    assert not any("commands:" in line for line in connected[1:])  # HELP on the first only
