"""Checking the operator's commands: schema, sequence, replay and the kill confirmation.

Pure: no I/O, no clock. The link hands each received payload with the app time it arrived
and gets a :class:`Verdict` back, which becomes the ack.

Sessions. Each command names the console's ``session`` (a nonce drawn when the console starts)
and the vehicle session it is ``to`` (the nonce this validator was made with, published in the
vehicle's status and every ack). A command to another vehicle session is refused
(``stale_session``): after a restart of the vehicle, nothing captured before it is accepted
again, although its replay memory is gone. Sequence numbers count within one console session:
they must increase strictly, with gaps of at most ``max_seq_jump``, so one command with
seq = 2⁵³ cannot lock the session out (it is refused as ``seq_jump`` and spends nothing); a
restarted console draws a new session and starts again from 1. A repeated number is a replay,
a smaller unseen one is out of order. Any command that passed these checks spends its number,
accepted or not, so a captured message cannot be replayed later. At most ``max_sessions``
console sessions are kept; the least recently used one is then forgotten and its later
commands are refused (``session_ended``), never judged afresh.

Kill is two-step: ``kill`` without a token is answered ``confirm`` with a fresh single-use
token; ``kill`` with that token before ``kill_confirm_timeout_s`` is accepted. A wrong or late
token refuses and forgets the pending kill, so a token cannot be guessed by trying.
"""

from __future__ import annotations

import hmac
import json
from collections import OrderedDict, deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from aaal_flight.ground.schema import (
    MAX_SEQ,
    MAX_TOKEN_LEN,
    SCHEMA_VERSION,
    SESSION_MAX_LEN,
    SESSION_MIN_LEN,
    AckStatus,
    CommandKind,
    Reason,
)

COMMAND_KEYS = frozenset({"v", "type", "seq", "cmd", "token", "session", "to"})
_HEX = frozenset("0123456789abcdef")


def _is_session(x: Any) -> bool:
    return isinstance(x, str) and SESSION_MIN_LEN <= len(x) <= SESSION_MAX_LEN and \
        _HEX.issuperset(x)


@dataclass
class _Session:
    """One console session's numbers: the last spent and the recent ones (replays)."""

    last_seq: int = 0
    seen: deque[int] | None = None


@dataclass(frozen=True)
class GroundCommand:
    """An accepted operator command, as the flight app receives it."""

    seq: int
    kind: CommandKind
    t_received_s: float  # app time the link received it


@dataclass(frozen=True)
class Verdict:
    """The validator's answer to one payload: what the ack will say."""

    status: AckStatus
    reason: Reason
    detail: str = ""
    seq: int | None = None
    kind: CommandKind | None = None
    token: str | None = None  # only with status CONFIRM
    expires_t_s: float | None = None  # app time the token expires (CONFIRM)
    t_s: float = 0.0

    @property
    def accepted(self) -> bool:
        return self.status is AckStatus.ACCEPTED

    @property
    def command(self) -> GroundCommand | None:
        if not self.accepted or self.seq is None or self.kind is None:
            return None
        return GroundCommand(self.seq, self.kind, self.t_s)


class _Malformed(Exception):
    def __init__(self, reason: Reason, detail: str = "", seq: int | None = None) -> None:
        super().__init__(reason.code)
        self.reason = reason
        self.detail = detail
        self.seq = seq


def _refuse_constant(name: str) -> Any:
    raise _Malformed(Reason.NOT_JSON, f"{name} is not JSON")


def _no_duplicates(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in pairs:
        if k in out:
            raise _Malformed(Reason.NOT_JSON, f"duplicate key {k!r}")
        out[k] = v
    return out


def _is_int(x: Any) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


class CommandValidator:
    """Turns raw command payloads into verdicts; keeps the sequence and kill state.

    ``token_source`` makes a fresh confirmation token (the link passes
    ``secrets.token_hex``-based one; tests pass a deterministic one).
    """

    def __init__(self, token_source: Callable[[], str], *, vehicle_session: str,
                 kill_confirm_timeout_s: float = 10.0, max_bytes: int = 1024,
                 replay_window: int = 1024, max_seq_jump: int = 1000,
                 max_sessions: int = 64) -> None:
        if not _is_session(vehicle_session):
            raise ValueError(f"vehicle_session {vehicle_session!r} must be 8..64 hex digits")
        self.vehicle_session = vehicle_session
        self._token_source = token_source
        self._kill_timeout_s = kill_confirm_timeout_s
        self._max_bytes = max_bytes
        self._replay_window = replay_window
        self._max_jump = max_seq_jump
        self._max_sessions = max_sessions
        self._sessions: OrderedDict[str, _Session] = OrderedDict()
        self._ended: deque[str] = deque(maxlen=16 * max_sessions)
        self._pending_kill: tuple[str, float] | None = None  # (token, expires at t_s)

    def last_seq(self, session: str) -> int:
        """The largest sequence number spent in console ``session`` (0 before any)."""
        s = self._sessions.get(session)
        return 0 if s is None else s.last_seq

    def check(self, payload: bytes, t_s: float, *, retained: bool = False) -> Verdict:
        """Judge one payload received at app time ``t_s``; never raises."""
        try:
            seq, kind, token, session, to = self._parse(payload)
        except _Malformed as exc:
            return Verdict(AckStatus.REFUSED, exc.reason, exc.detail, seq=exc.seq, t_s=t_s)

        def refuse(reason: Reason, detail: str = "") -> Verdict:
            return Verdict(AckStatus.REFUSED, reason, detail, seq=seq, kind=kind, t_s=t_s)

        if retained:
            # A retained command would be replayed by the broker on every reconnect.
            return refuse(Reason.RETAINED)
        if to != self.vehicle_session:
            return refuse(Reason.STALE_SESSION, f"this vehicle's session is "
                                                f"{self.vehicle_session}")
        if session in self._ended:
            return refuse(Reason.SESSION_ENDED)
        s = self._sessions.get(session) or _Session(seen=deque(maxlen=self._replay_window))
        assert s.seen is not None
        if seq in s.seen:
            return refuse(Reason.REPLAYED, f"seq {seq} was already used")
        if seq <= s.last_seq:
            return refuse(Reason.OUT_OF_ORDER, f"seq {seq} <= last {s.last_seq}")
        if seq > s.last_seq + self._max_jump:
            return refuse(Reason.SEQ_JUMP, f"seq {seq} > last {s.last_seq} + {self._max_jump}")
        self._spend(session, s, seq)
        if kind is CommandKind.KILL:
            return self._kill(seq, token, t_s)
        return Verdict(AckStatus.ACCEPTED, Reason.OK, seq=seq, kind=kind, t_s=t_s)

    def _spend(self, session: str, s: _Session, seq: int) -> None:
        assert s.seen is not None
        s.seen.append(seq)
        s.last_seq = seq
        self._sessions[session] = s
        self._sessions.move_to_end(session)
        while len(self._sessions) > self._max_sessions:
            old, _ = self._sessions.popitem(last=False)
            self._ended.append(old)

    def _kill(self, seq: int, token: str | None, t_s: float) -> Verdict:
        kind = CommandKind.KILL
        if token is None:
            new = self._token_source()
            expires = t_s + self._kill_timeout_s
            self._pending_kill = (new, expires)
            return Verdict(AckStatus.CONFIRM, Reason.CONFIRM_KILL,
                           f"resend kill with this token within {self._kill_timeout_s:g} s",
                           seq=seq, kind=kind, token=new, expires_t_s=expires, t_s=t_s)
        pending, self._pending_kill = self._pending_kill, None  # single use, win or lose
        if pending is None:
            return Verdict(AckStatus.REFUSED, Reason.NO_KILL_PENDING, seq=seq, kind=kind, t_s=t_s)
        expected, expires = pending
        if t_s > expires:
            return Verdict(AckStatus.REFUSED, Reason.TOKEN_EXPIRED,
                           f"{t_s - expires:.1f} s late", seq=seq, kind=kind, t_s=t_s)
        if not hmac.compare_digest(token.encode(), expected.encode()):
            return Verdict(AckStatus.REFUSED, Reason.TOKEN_MISMATCH, seq=seq, kind=kind, t_s=t_s)
        return Verdict(AckStatus.ACCEPTED, Reason.OK, seq=seq, kind=kind, t_s=t_s)

    def _parse(self, payload: bytes) -> tuple[int, CommandKind, str | None, str, str | None]:
        if not isinstance(payload, bytes | bytearray):
            raise _Malformed(Reason.NOT_JSON, f"payload is a {type(payload).__name__}")
        if len(payload) > self._max_bytes:
            raise _Malformed(Reason.TOO_LARGE, f"{len(payload)} > {self._max_bytes} bytes")
        try:
            doc = json.loads(payload.decode("utf-8"), parse_constant=_refuse_constant,
                             object_pairs_hook=_no_duplicates)
        except _Malformed:
            raise
        except (UnicodeDecodeError, ValueError, RecursionError) as exc:
            raise _Malformed(Reason.NOT_JSON, str(exc)[:80]) from None
        if not isinstance(doc, dict):
            raise _Malformed(Reason.NOT_OBJECT, f"got a {type(doc).__name__}")
        # The sequence number is read first, so even a refusal can name the command it answers.
        raw_seq = doc.get("seq")
        seq = raw_seq if _is_int(raw_seq) and 1 <= raw_seq <= MAX_SEQ else None
        if not (_is_int(doc.get("v")) and doc["v"] == SCHEMA_VERSION):
            raise _Malformed(Reason.BAD_VERSION, f"v={doc.get('v')!r}", seq)
        if doc.get("type") != "command":
            raise _Malformed(Reason.BAD_TYPE, f"type={doc.get('type')!r}"[:80], seq)
        unknown = sorted(set(doc) - COMMAND_KEYS)
        if unknown:
            raise _Malformed(Reason.UNKNOWN_KEY, f"key {unknown[0]!r}"[:80], seq)
        if seq is None:
            raise _Malformed(Reason.BAD_SEQ, f"seq={raw_seq!r}"[:80])
        try:
            kind = CommandKind(doc.get("cmd"))
        except ValueError:
            raise _Malformed(Reason.UNKNOWN_COMMAND, f"cmd={doc.get('cmd')!r}"[:80], seq) \
                from None
        token = doc.get("token")
        if "token" in doc:
            if (kind is not CommandKind.KILL or not isinstance(token, str)
                    or not 1 <= len(token) <= MAX_TOKEN_LEN):
                raise _Malformed(Reason.BAD_TOKEN, "", seq)
        session, to = doc.get("session"), doc.get("to")
        if not _is_session(session) or not (to is None or _is_session(to)):
            raise _Malformed(Reason.BAD_SESSION, "", seq)
        return seq, kind, token, session, to
