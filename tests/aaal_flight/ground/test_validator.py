"""CommandValidator: schema, sequence, replay and the two-step kill, without any I/O."""

from __future__ import annotations

import itertools
import json

from hypothesis import given, settings
from hypothesis import strategies as st

from aaal_flight.ground.schema import AckStatus, CommandKind, Reason, command_payload, encode
from aaal_flight.ground.validator import CommandValidator

VS = "ab" * 8  # the vehicle's session
CS = "cd" * 8  # the console's session


def make(**kw: object) -> CommandValidator:
    counter = itertools.count(1)
    return CommandValidator(lambda: f"tok{next(counter)}", vehicle_session=VS,
                            kill_confirm_timeout_s=10.0, **kw)  # type: ignore[arg-type]


def cmd(seq: int, kind: str, token: str | None = None, *, session: str = CS,
        to: str | None = VS) -> bytes:
    return encode(command_payload(seq, kind, token, session=session, to=to))


def test_that_every_command_but_kill_is_accepted_with_increasing_seq() -> None:
    v = make()
    kinds = [k for k in CommandKind if k is not CommandKind.KILL]
    for seq, kind in enumerate(kinds, start=1):
        verdict = v.check(cmd(seq * 10, kind), t_s=1.0)
        assert verdict.accepted, verdict
        assert verdict.command is not None
        assert (verdict.command.seq, verdict.command.kind) == (seq * 10, kind)
    assert v.last_seq(CS) == len(kinds) * 10


def test_that_one_huge_seq_cannot_lock_the_session_out() -> None:
    # Before: seq = 2**53 was accepted and every later command failed out_of_order.
    v = make()
    assert v.check(cmd(1, "hold"), 0.0).accepted
    jump = v.check(cmd(2**53, "hold"), 0.0)
    assert (jump.status, jump.reason) == (AckStatus.REFUSED, Reason.SEQ_JUMP)
    assert v.check(cmd(2, "land"), 0.0).accepted
    assert v.check(cmd(2 + 1000, "land"), 0.0).accepted  # a gap of max_seq_jump is allowed


def test_that_a_restarted_vehicle_accepts_nothing_captured_before() -> None:
    old = make()
    captured = cmd(1, "land")
    assert old.check(captured, 0.0).accepted
    new = CommandValidator(lambda: "t", vehicle_session="ef" * 8)  # restarted: memory gone
    stale = new.check(captured, 0.0)
    assert (stale.status, stale.reason) == (AckStatus.REFUSED, Reason.STALE_SESSION)
    assert "ef" * 8 in stale.detail
    assert new.check(cmd(1, "land", to="ef" * 8), 0.0).accepted
    assert new.check(cmd(2, "hold", to=None), 0.0).reason is Reason.STALE_SESSION


def test_that_a_restarted_console_starts_afresh_and_cannot_replay_the_old_one() -> None:
    v = make()
    for seq in (1, 2, 3):
        assert v.check(cmd(seq, "hold"), 0.0).accepted
    assert v.check(cmd(1, "hold", session="01" * 8), 0.0).accepted  # the new console
    assert v.check(cmd(2, "hold"), 0.0).reason is Reason.REPLAYED    # the old one's capture


def test_that_a_forgotten_console_session_is_refused_not_judged_afresh() -> None:
    v = make(max_sessions=2)
    for s in ("01" * 8, "02" * 8, "03" * 8):
        assert v.check(cmd(1, "hold", session=s), 0.0).accepted
    assert v.check(cmd(1, "hold", session="01" * 8), 0.0).reason is Reason.SESSION_ENDED
    assert v.check(cmd(2, "hold", session="03" * 8), 0.0).accepted


def test_that_a_repeated_seq_is_a_replay_and_a_smaller_one_out_of_order() -> None:
    v = make()
    assert v.check(cmd(5, "hold"), 0.0).accepted
    assert v.check(cmd(7, "hold"), 0.0).accepted
    replay = v.check(cmd(5, "hold"), 0.0)
    assert (replay.status, replay.reason) == (AckStatus.REFUSED, Reason.REPLAYED)
    late = v.check(cmd(6, "land"), 0.0)
    assert (late.status, late.reason) == (AckStatus.REFUSED, Reason.OUT_OF_ORDER)
    assert v.check(cmd(8, "land"), 0.0).accepted


def test_that_a_retained_command_is_refused_and_does_not_spend_its_seq() -> None:
    v = make()
    verdict = v.check(cmd(3, "land"), 0.0, retained=True)
    assert verdict.reason is Reason.RETAINED and not verdict.accepted
    assert v.check(cmd(3, "land"), 0.0).accepted


def test_that_kill_needs_the_token_from_its_confirm_ack() -> None:
    v = make()
    ask = v.check(cmd(1, "kill"), t_s=100.0)
    assert ask.status is AckStatus.CONFIRM and ask.token == "tok1"
    assert ask.command is None  # nothing reaches the app before the confirmation
    assert ask.expires_t_s == 110.0
    ok = v.check(cmd(2, "kill", "tok1"), t_s=105.0)
    assert ok.accepted and ok.command is not None and ok.command.kind is CommandKind.KILL


def test_that_a_wrong_late_or_unrequested_kill_token_is_refused_and_single_use() -> None:
    v = make()
    assert v.check(cmd(1, "kill", "tok1"), 0.0).reason is Reason.NO_KILL_PENDING
    v.check(cmd(2, "kill"), 0.0)  # tok1
    assert v.check(cmd(3, "kill", "nope"), 1.0).reason is Reason.TOKEN_MISMATCH
    # The mismatch forgot the pending kill: the right token no longer works.
    assert v.check(cmd(4, "kill", "tok1"), 1.0).reason is Reason.NO_KILL_PENDING
    v.check(cmd(5, "kill"), 20.0)  # tok2, expires at 30
    assert v.check(cmd(6, "kill", "tok2"), 30.5).reason is Reason.TOKEN_EXPIRED
    # A replay of the accepted confirmation cannot kill twice.
    v.check(cmd(7, "kill"), 40.0)  # tok3
    assert v.check(cmd(8, "kill", "tok3"), 41.0).accepted
    assert v.check(cmd(8, "kill", "tok3"), 41.0).reason is Reason.REPLAYED


def test_that_each_schema_violation_has_its_own_reason() -> None:
    v = CommandValidator(lambda: "t", vehicle_session=VS, max_bytes=200)
    good = {"v": 1, "type": "command", "seq": 1, "cmd": "hold", "session": CS, "to": VS}
    cases = {
        b"\xff\xfe": Reason.NOT_JSON,
        b'{"v":1,"v":1}': Reason.NOT_JSON,
        b'{"v":NaN}': Reason.NOT_JSON,
        b"[1,2]": Reason.NOT_OBJECT,
        b"x" * 201: Reason.TOO_LARGE,
        json.dumps({**good, "v": 2}).encode(): Reason.BAD_VERSION,
        json.dumps({**good, "v": True}).encode(): Reason.BAD_VERSION,
        json.dumps({**good, "type": "ack"}).encode(): Reason.BAD_TYPE,
        json.dumps({**good, "extra": 1}).encode(): Reason.UNKNOWN_KEY,
        json.dumps({**good, "seq": 0}).encode(): Reason.BAD_SEQ,
        json.dumps({**good, "seq": 1.0}).encode(): Reason.BAD_SEQ,
        json.dumps({**good, "seq": True}).encode(): Reason.BAD_SEQ,
        json.dumps({**good, "seq": 2**53 + 1}).encode(): Reason.BAD_SEQ,
        json.dumps({**good, "cmd": "selfdestruct"}).encode(): Reason.UNKNOWN_COMMAND,
        json.dumps({**good, "token": "abc"}).encode(): Reason.BAD_TOKEN,
        json.dumps({**good, "cmd": "kill", "token": 5}).encode(): Reason.BAD_TOKEN,
        json.dumps({**good, "cmd": "kill", "token": ""}).encode(): Reason.BAD_TOKEN,
        json.dumps({**good, "session": "short"}).encode(): Reason.BAD_SESSION,
        json.dumps({**good, "session": "XY" * 8}).encode(): Reason.BAD_SESSION,
        json.dumps({**good, "to": 5}).encode(): Reason.BAD_SESSION,
        json.dumps({k: x for k, x in good.items() if k != "session"}).encode():
            Reason.BAD_SESSION,
    }
    for payload, reason in cases.items():
        verdict = v.check(payload, 0.0)
        assert (verdict.status, verdict.reason) == (AckStatus.REFUSED, reason), payload
    # None of them spent a sequence number.
    assert v.last_seq(CS) == 0 and v.check(json.dumps(good).encode(), 0.0).accepted


def test_that_a_refusal_names_the_seq_when_the_payload_carried_one() -> None:
    v = make()
    verdict = v.check(b'{"v":1,"type":"command","seq":42,"cmd":"jump","session":"cdcdcdcd"}',
                      0.0)
    assert verdict.reason is Reason.UNKNOWN_COMMAND and verdict.seq == 42


json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner,
                                                                max_size=4),
    max_leaves=12)


def _hex(x: object) -> bool:
    return isinstance(x, str) and 8 <= len(x) <= 64 and all(c in "0123456789abcdef" for c in x)


def semantic_refusal(doc: dict, verdict) -> bool:  # noqa: ANN001
    """A schema-valid command may still be refused past the schema, for these reasons only."""
    return (verdict.reason is Reason.NO_KILL_PENDING
            or (verdict.reason is Reason.STALE_SESSION and doc.get("to") != VS)
            or (verdict.reason is Reason.SEQ_JUMP and doc.get("seq", 0) > 1000))


def _is_valid_command(doc: object) -> bool:
    """The schema, restated independently: what the validator must accept."""
    if not isinstance(doc, dict) or set(doc) - {"v", "type", "seq", "cmd", "token", "session",
                                                "to"}:
        return False
    if not (_hex(doc.get("session")) and ("to" in doc and (doc["to"] is None
                                                            or _hex(doc["to"])))):
        return False
    seq, v = doc.get("seq"), doc.get("v")
    ok = (type(v) is int and v == 1 and doc.get("type") == "command" and type(seq) is int
          and 1 <= seq <= 2**53 and isinstance(doc.get("cmd"), str)
          and doc["cmd"] in {k.value for k in CommandKind})
    if ok and "token" in doc:
        tok = doc["token"]
        ok = doc["cmd"] == "kill" and isinstance(tok, str) and 1 <= len(tok) <= 64
    return ok


mutated_commands = st.fixed_dictionaries(
    {}, optional={"v": json_values | st.just(1), "type": json_values | st.just("command"),
                  "seq": json_values | st.integers(1, 10), "cmd": json_values
                  | st.sampled_from([k.value for k in CommandKind]),
                  "token": json_values, "x": json_values,
                  "session": json_values | st.just(CS), "to": json_values | st.just(VS)})


@settings(max_examples=300, deadline=None)
@given(raw=st.binary(max_size=300))
def test_that_random_bytes_are_refused_without_raising(raw: bytes) -> None:
    verdict = make().check(raw, 0.0)
    try:
        doc = json.loads(raw)
    except ValueError:
        doc = None
    assert verdict.accepted == (_is_valid_command(doc) and "token" not in doc  # type: ignore
                                and doc.get("to") == VS and doc["seq"] <= 1000)  # type: ignore


@settings(max_examples=400, deadline=None)
@given(doc=mutated_commands | json_values)
def test_that_generated_malformed_commands_are_all_refused(doc: object) -> None:
    payload = json.dumps(doc).encode()
    verdict = make().check(payload, 0.0)
    if not _is_valid_command(doc):
        assert verdict.status is AckStatus.REFUSED, (doc, verdict)
        assert verdict.command is None
    else:
        # A valid kill with a token refers to no pending kill: refused too, for that reason.
        assert verdict.status is not AckStatus.REFUSED or semantic_refusal(doc, verdict)
