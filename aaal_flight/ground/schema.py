"""The ground-link payloads: versioned JSON, described in docs/ground-link-schema.json.

Every payload is a JSON object with ``"v": SCHEMA_VERSION`` and a ``"type"``. The vehicle
publishes ``telemetry``, ``event``, ``ack`` and ``status``; the operator publishes ``command``.
This module builds the vehicle's payloads and names the vocabulary; checking the operator's
commands is :mod:`aaal_flight.ground.validator`'s job.
"""

from __future__ import annotations

import dataclasses
import enum
import json
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

SCHEMA_VERSION = 1


class CommandKind(enum.StrEnum):
    """What the operator may ask for; ``kill`` needs a confirmation token (two steps)."""

    START_LANDING = "start_landing"
    HOLD = "hold"
    ABORT = "abort"
    LAND = "land"
    DISARM = "disarm"
    KILL = "kill"


class AckStatus(enum.StrEnum):
    ACCEPTED = "accepted"  # valid, delivered to the flight app
    REFUSED = "refused"  # see the reason; nothing was delivered
    CONFIRM = "confirm"  # kill: send it again with the token in this ack, before it expires


class Reason(enum.Enum):
    """Why an ack says what it says: a stable code (the value's first part) and a message."""

    OK = ("ok", "command accepted")
    CONFIRM_KILL = ("confirm_kill", "kill needs confirmation: resend with the token")
    TOO_LARGE = ("too_large", "payload is larger than the allowed size")
    NOT_JSON = ("not_json", "payload is not a UTF-8 JSON document")
    NOT_OBJECT = ("not_object", "payload is not a JSON object")
    BAD_VERSION = ("bad_version", f"field 'v' must be the integer {SCHEMA_VERSION}")
    BAD_TYPE = ("bad_type", "field 'type' must be 'command'")
    UNKNOWN_KEY = ("unknown_key", "payload has a key the schema does not define")
    BAD_SEQ = ("bad_seq", "field 'seq' must be an integer in [1, 2**53]")
    UNKNOWN_COMMAND = ("unknown_command", "field 'cmd' is not a known command")
    BAD_TOKEN = ("bad_token", "field 'token' is only for kill and must be a short string")
    BAD_SESSION = ("bad_session", "fields 'session' and 'to' must be short hex strings")
    STALE_SESSION = ("stale_session",
                     "field 'to' is not this vehicle's session (see its status and acks)")
    SESSION_ENDED = ("session_ended", "this console session was forgotten; start a new one")
    SEQ_JUMP = ("seq_jump", "sequence number jumps too far ahead of the session's last one")
    RETAINED = ("retained", "a retained message is not a live command")
    REPLAYED = ("replayed", "this sequence number was already used")
    OUT_OF_ORDER = ("out_of_order", "sequence number is below the last one accepted")
    NO_KILL_PENDING = ("no_kill_pending", "kill token given but no kill was requested")
    TOKEN_EXPIRED = ("token_expired", "kill confirmation came too late; request it again")
    TOKEN_MISMATCH = ("token_mismatch", "kill token does not match; request it again")
    BUSY = ("busy", "command queue is full; the flight app is not reading commands")

    @property
    def code(self) -> str:
        return self.value[0]

    @property
    def message(self) -> str:
        return self.value[1]


MAX_SEQ = 2**53  # the largest integer every JSON reader holds exactly
MAX_TOKEN_LEN = 64
# Console and vehicle session nonces: hex, 8..64 characters (secrets.token_hex(8) = 16).
SESSION_MIN_LEN, SESSION_MAX_LEN = 8, 64


def to_jsonable(obj: Any) -> Any:
    """Turn app data (numpy arrays and scalars, enums, dataclasses) into plain JSON values.

    Non-finite floats become ``None``: JSON has no NaN, and a reader must not choke on one.
    """
    if obj is None or isinstance(obj, bool | str):
        return obj
    if isinstance(obj, enum.Enum):
        return to_jsonable(obj.value) if isinstance(obj.value, str | int | float) else obj.name
    if isinstance(obj, int | np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        value = float(obj)
        return value if math.isfinite(value) else None
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.ndarray):
        return [to_jsonable(v) for v in obj.tolist()]
    if isinstance(obj, Mapping):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, list | tuple):
        return [to_jsonable(v) for v in obj]
    raise TypeError(f"cannot put a {type(obj).__name__} into a ground-link payload: {obj!r}")


def encode(payload: Mapping[str, Any]) -> bytes:
    """Compact UTF-8 JSON of an already plain payload (see :func:`to_jsonable`)."""
    return json.dumps(payload, separators=(",", ":"), allow_nan=False).encode()


def telemetry_payload(vehicle: str, n: int, t_s: float, state: Mapping[str, Any],
                      link: Mapping[str, Any]) -> dict[str, Any]:
    """Telemetry sample number ``n`` taken at app time ``t_s``; ``state`` is free-form app data
    whose well-known keys (q, e_p_m, px4_mode, armed, ...) are typed in the schema."""
    return {"v": SCHEMA_VERSION, "type": "telemetry", "vehicle": vehicle, "n": n,
            "t_s": to_jsonable(t_s), "state": to_jsonable(state), "link": to_jsonable(link)}


def event_payload(vehicle: str, n: int, t_s: float, kind: str, text: str,
                  data: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Event number ``n`` (mode change, abort, landing, refused command, link...)."""
    return {"v": SCHEMA_VERSION, "type": "event", "vehicle": vehicle, "n": n,
            "t_s": to_jsonable(t_s), "kind": kind, "text": text,
            "data": to_jsonable(dict(data or {}))}


def status_payload(vehicle: str, online: bool, session: str | None = None) -> dict[str, Any]:
    """Retained presence message; the broker publishes the offline one as our last will.
    ``session`` is the vehicle's session nonce, which commands must carry as ``to``."""
    out: dict[str, Any] = {"v": SCHEMA_VERSION, "type": "status", "vehicle": vehicle,
                           "online": online}
    if session is not None:
        out["session"] = session
    return out


def command_payload(seq: int, kind: CommandKind | str, token: str | None = None, *,
                    session: str, to: str | None) -> dict[str, Any]:
    """What the operator console sends: ``seq`` counts within the console's ``session``;
    ``to`` is the vehicle session it is meant for (null until the console has seen one)."""
    out: dict[str, Any] = {"v": SCHEMA_VERSION, "type": "command", "seq": seq,
                           "cmd": str(CommandKind(kind)), "session": session, "to": to}
    if token is not None:
        out["token"] = token
    return out


def ack_payload(vehicle: str, t_s: float, status: AckStatus, reason: Reason, *, detail: str = "",
                seq: int | None = None, cmd: CommandKind | None = None,
                token: str | None = None, expires_in_s: float | None = None,
                session: str | None = None) -> dict[str, Any]:
    """The answer to one command; ``seq``/``cmd`` are null when the payload did not carry them.
    ``session`` is the vehicle's session nonce (so a console learns it from any ack)."""
    out: dict[str, Any] = {"v": SCHEMA_VERSION, "type": "ack", "vehicle": vehicle,
                           "session": session,
                           "t_s": to_jsonable(t_s), "seq": seq,
                           "cmd": None if cmd is None else str(cmd), "status": str(status),
                           "reason": reason.code, "detail": detail or reason.message}
    if token is not None:
        out["token"] = token
        out["expires_in_s"] = to_jsonable(expires_in_s)
    return out
